"""
Flight truth simulation: JSBSim 6-DOF with the Goman–Khrabrov aerodynamics.

JSBSim integrates the rigid-body equations of motion over a rotating WGS84
Earth with its standard atmosphere and gravity, using the mass properties
and reference geometry of the project's aircraft definition
(``aerostate_ros/sim/aircraft/<name>/<name>.xml``, checked against the
configuration when loaded). The aerodynamic coefficients come from the
library: every time step :class:`FlightSimulation` evaluates
``Aircraft.outputs`` (Goman & Khrabrov 1994, Eqs. 10, 11, 13, 14) at
JSBSim's current state and writes them to the aircraft's ``aerostate/C_*``
properties, and JSBSim applies

    F = q̄S·(C_X, C_Y, C_Z),   M = q̄S·(b·C_l, c̄·C_m, b·C_n)

in body axes at the CG (aerodynamic reference point = CG). The flow states
(x, C_l^vor) are advanced in lockstep by the library's exact first-order-hold
step (``Aircraft.step``, Eqs. 3, 10) between consecutive JSBSim states.

Order within one step of length h (JSBSim runs Propagate first and the
force models last, so a second, non-integrating pass is needed for the
forces to belong to the state they are computed at):

1. the state s_k is JSBSim's after its last integrating pass;
2. α̇, β̇ are computed from JSBSim's body accelerations of that pass (the
   formulas of JSBSim's FGAuxiliary), which used the previous coefficients
   C_(k-1): the aerodynamic part of α̇ lags by one step h (2.5 ms at
   400 Hz); the kinematic and gravity parts are current. This breaks the
   algebraic loop through C_Zα̇ and C_mα̇;
3. the pilot's commands move the actuators and the engine;
   x_k = step(x_(k-1), u_(k-1), u_k, h); C_k = outputs(x_k, u_k);
4. a pass with integration suspended recomputes JSBSim's forces,
   moments and accelerations at s_k with C_k (this is the recorded sample k);
5. an integrating pass advances s_k → s_(k+1) with those accelerations.

Units: JSBSim works in ft, lbf, slug; everything leaving this module is SI.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import warnings

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft, COEFFICIENTS
from aerostate_ros.model.base import Inputs
import jsbsim
import numpy as np
from scipy.optimize import fsolve

AIRCRAFT_DIR = Path(__file__).resolve().parent / 'aircraft'

# Exact unit definitions (JSBSim's own conversion constants agree to ~1e-9).
FT = 0.3048                      # m
LBF = 4.4482216152605            # N
SLUG = LBF / FT                  # kg (1 lbf / (1 ft/s²))
PSF = LBF / FT ** 2              # Pa
SLUG_FT3 = SLUG / FT ** 3        # kg/m³
SLUG_FT2 = SLUG * FT ** 2        # kg·m²

# Relative tolerance of the check that the JSBSim aircraft definition matches
# the configuration (the XML holds the converted values to 9 digits).
DEFINITION_TOLERANCE = 1e-6

# Largest trim residual accepted: u̇, ẇ in m/s², c̄·q̇ in m/s².
TRIM_TOLERANCE = 1e-8

# JSBSim's default rectangular Euler for the rotational states costs ~0.5 deg
# of alpha_max in the pitch-up at 400 Hz; 3rd-order Adams-Bashforth
# (FGPropagate::eAdamsBashforth3) for all four integrations removes it.
INTEGRATORS = ('rate/rotational', 'position/rotational', 'rate/translational',
               'position/translational')
ADAMS_BASHFORTH_3 = 4

MIN_RATE_HZ = 100.0
MAX_RATE_HZ = 2000.0


@dataclass(frozen=True)
class Actuator:
    """
    Control-surface servo: first-order lag with rate and position limits.

        δ̇ = clip((δ_cmd − δ)/τ, −rate_limit, rate_limit),  |δ| ≤ limit

    Limits and the 1/20.2 s lag are those of the F-16 model of Stevens &
    Lewis, "Aircraft Control and Simulation" (the source of the generic
    fighter's mass properties).
    """

    limit: float               # rad
    rate_limit: float          # rad/s
    time_constant: float = 1.0 / 20.2   # s

    def advance(self, position: float, command: float, dt: float) -> float:
        """Position after ``dt`` with the command held (exact for the unsaturated lag)."""
        command = min(max(command, -self.limit), self.limit)
        target = command + (position - command) * math.exp(-dt / self.time_constant)
        step = min(max(target - position, -self.rate_limit * dt), self.rate_limit * dt)
        return position + step


ELEVATOR = Actuator(math.radians(25.0), math.radians(60.0))
AILERON = Actuator(math.radians(21.5), math.radians(80.0))
RUDDER = Actuator(math.radians(30.0), math.radians(120.0))
SERVOS = (ELEVATOR, AILERON, RUDDER)


@dataclass(frozen=True)
class Engine:
    """
    Thrust along the body x axis through the CG, following the throttle with a lag.

        T_cmd = throttle·T_max·(ρ/ρ0)^0.7,   τ·Ṫ + T = T_cmd

    The density lapse is the usual turbofan approximation; the first-order
    spool lag keeps the thrust (and the accelerometer) continuous when the
    pilot slams the throttle.
    """

    max_thrust_sl: float = 120e3      # N, afterburner class of the F-16's engines
    sea_level_density: float = 1.225  # kg/m³
    lapse_exponent: float = 0.7
    spool_time_constant: float = 1.0  # s

    def max_thrust(self, density: float) -> float:
        return self.max_thrust_sl * (density / self.sea_level_density) ** self.lapse_exponent

    def advance(self, thrust: float, throttle: float, density: float, dt: float) -> float:
        """Thrust after ``dt`` with throttle and density held (exact for the lag)."""
        command = min(max(throttle, 0.0), 1.0) * self.max_thrust(density)
        return command + (thrust - command) * math.exp(-dt / self.spool_time_constant)


ENGINE = Engine()


@dataclass(frozen=True)
class ControlCommand:
    """What the pilot asks for: surface commands in rad, throttle in [0, 1]."""

    elevator: float
    aileron: float = 0.0
    rudder: float = 0.0
    throttle: float = 0.0


@dataclass(frozen=True)
class FlightState:
    """The state a pilot sees at one time: SI, rad, body FRD rates."""

    t: float
    alpha: float
    beta: float
    airspeed: float
    p: float
    q: float
    r: float
    phi: float
    theta: float
    psi: float
    altitude: float            # m above sea level
    climb_rate: float          # m/s, up
    qbar: float                # Pa


@dataclass(frozen=True)
class Trim:
    """Wings-level, straight and level flight: θ = α, φ = 0, all rates zero."""

    altitude: float            # m above sea level
    airspeed: float            # m/s
    alpha: float               # rad
    elevator: float            # rad
    throttle: float            # [0, 1]
    thrust: float              # N


_SAMPLE_SCALARS = ('t', 'alpha', 'beta', 'airspeed', 'alpha_dot', 'beta_dot', 'u', 'v', 'w',
                   'p', 'q', 'r', 'phi', 'theta', 'psi', 'altitude', 'elevator', 'aileron',
                   'rudder', 'throttle', 'thrust', 'qbar', 'density', 'x', 'C_l_vor', 'x_dot',
                   'C_l_vor_dot') + COEFFICIENTS
_SAMPLE_VECTORS = ('earth_rate', 'specific_force', 'angular_acceleration', 'aero_force',
                   'aero_moment')


class FlightSimulation:
    """
    One aircraft flying in JSBSim with the library's aerodynamics.

    ``model`` is the :class:`Aircraft` of a configuration; the JSBSim
    definition ``aircraft_dir/<model.name>/<model.name>.xml`` must carry the
    same mass properties and reference geometry (checked here). Use
    :meth:`trim`, then :meth:`start`, then alternate :meth:`apply` (with the
    pilot's command for the current state) and :meth:`advance`.

    ``unsteady_loads(step, x) -> {coefficient: increment}`` (optional, e.g.
    :class:`~aerostate_ros.sim.model_error.Buffet`) adds loads to the
    model's coefficients of each step after the trim; they act on the
    aircraft and are recorded, but do not enter the flow states.
    """

    def __init__(self, model: Aircraft, rate_hz: float = 400.0, aircraft_dir=AIRCRAFT_DIR,
                 engine: Engine = ENGINE, unsteady_loads=None):
        if not isinstance(model, Aircraft):
            raise AerostateError(f'flight simulation: needs an aircraft configuration, '
                                 f'got a {type(model).__name__} model')
        if not (MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
            raise AerostateError(f'rate_hz: must lie in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], '
                                 f'got {rate_hz!r}')
        self.model = model
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.engine = engine
        self.unsteady_loads = unsteady_loads
        self.fdm = self._load(Path(aircraft_dir), model.name)
        self.fdm.set_dt(self.dt)
        for integrator in INTEGRATORS:
            self.fdm[f'simulation/integrator/{integrator}'] = ADAMS_BASHFORTH_3
        self._check_definition()
        self.controls = (0.0, 0.0, 0.0)
        self.throttle = 0.0
        self.thrust = 0.0
        self.flow = np.zeros(model.n_states)
        self.steps = 0
        self._inputs = None

    # --- set-up ---------------------------------------------------------------

    @staticmethod
    def _load(aircraft_dir: Path, name: str):
        definition = aircraft_dir / name / f'{name}.xml'
        if not definition.is_file():
            raise AerostateError(f'{definition}: no JSBSim aircraft definition for '
                                 f'configuration {name!r}')
        jsbsim.FGJSBBase().debug_lvl = 0        # no banner or load report on stdout
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        fdm.set_aircraft_path(str(aircraft_dir))
        if not fdm.load_model(name):
            raise AerostateError(f'{definition}: JSBSim could not load the aircraft definition')
        return fdm

    def _check_definition(self):
        """Check that the XML's mass properties and geometry are the configuration's."""
        fdm, g, m = self.fdm, self.model.geometry, self.model.mass
        self._set_initial(1000.0, 100.0, 0.0)
        fdm.run_ic()                # JSBSim computes the inertia tensor in its first pass
        J = self.inertia_tensor()
        pairs = {
            'reference.area_m2': (fdm['metrics/Sw-sqft'] * FT ** 2, g.area_m2),
            'reference.chord_m': (fdm['metrics/cbarw-ft'] * FT, g.chord_m),
            'reference.span_m': (fdm['metrics/bw-ft'] * FT, g.span_m),
            'mass.mass_kg': (fdm['inertia/mass-slugs'] * SLUG, m.mass_kg),
            'mass.Ixx': (J[0, 0], m.Ixx), 'mass.Iyy': (J[1, 1], m.Iyy),
            'mass.Izz': (J[2, 2], m.Izz), 'mass.Ixz': (-J[0, 2], m.Ixz),
        }
        scale = {'mass.Ixz': m.Ixx}     # Ixz may be 0: compare it relative to Ixx
        wrong = [f'{key} {have:.6g} (configuration {want:.6g})'
                 for key, (have, want) in pairs.items()
                 if abs(have - want) > DEFINITION_TOLERANCE * abs(scale.get(key, want))]
        if wrong:
            raise AerostateError(f'JSBSim aircraft {self.model.name!r} does not match the '
                                 f'configuration: ' + '; '.join(wrong))

    def inertia_tensor(self) -> np.ndarray:
        """Return JSBSim's inertia tensor about the CG, body axes, kg·m²."""
        with warnings.catch_warnings():
            # jsbsim 1.3.3 returns an np.matrix, which numpy flags as pending deprecation
            warnings.simplefilter('ignore', PendingDeprecationWarning)
            return np.array(self.fdm.get_mass_balance().get_J(), dtype=float) * SLUG_FT2

    def _set_initial(self, altitude, airspeed, alpha):
        fdm = self.fdm
        fdm['ic/h-sl-ft'] = altitude / FT
        fdm['ic/vt-fps'] = airspeed / FT
        fdm['ic/alpha-rad'] = alpha
        fdm['ic/beta-rad'] = 0.0
        fdm['ic/theta-rad'] = alpha            # level: γ = θ − α = 0
        fdm['ic/phi-rad'] = 0.0
        fdm['ic/psi-true-rad'] = 0.0
        for rate in ('p', 'q', 'r'):
            fdm[f'ic/{rate}-rad_sec'] = 0.0
        fdm['ic/lat-geod-rad'] = 0.0
        fdm['ic/long-gc-rad'] = 0.0

    def trim(self, altitude: float, alpha: float) -> Trim:
        """
        Straight and level flight at ``alpha``: solve for airspeed, elevator, thrust.

        The residuals are JSBSim's own accelerations u̇, ẇ, q̇ (rotating
        Earth, its gravity and atmosphere) with the model's steady flow
        state x0(α); scipy's ``fsolve`` starts from the flat-Earth solution
        q̄ = −m·g·cos α/(S·C_Z), δe = −C_m(δe=0)/C_mδe.
        """
        model, fdm = self.model, self.fdm
        S, mass = model.geometry.area_m2, model.mass.mass_kg

        def coefficients(airspeed, elevator):
            u = Inputs(alpha=alpha, airspeed=airspeed, elevator=elevator)
            return model.outputs(model.steady_state(u), u)

        self._set_initial(altitude, 100.0, alpha)
        fdm.run_ic()
        density = fdm['atmosphere/rho-slugs_ft3'] * SLUG_FT3
        gravity = fdm['accelerations/gravity-ft_sec2'] * FT
        elevator0 = -coefficients(100.0, 0.0)['C_m'] / model.d['C_mde']
        C = coefficients(100.0, elevator0)
        if C['C_Z'] >= 0.0:
            raise AerostateError(f'trim: no lift at alpha {math.degrees(alpha):.1f} deg')
        qbar0 = -mass * gravity * math.cos(alpha) / (S * C['C_Z'])
        thrust0 = mass * gravity * math.sin(alpha) - qbar0 * S * C['C_X']

        def residuals(unknowns):
            airspeed, elevator, thrust = unknowns
            self._set_initial(altitude, airspeed, alpha)
            self._write_coefficients(coefficients(airspeed, elevator))
            fdm['external_reactions/thrust/magnitude'] = thrust / LBF
            fdm.run_ic()
            return [fdm['accelerations/udot-ft_sec2'] * FT, fdm['accelerations/wdot-ft_sec2'] * FT,
                    fdm['accelerations/qdot-rad_sec2'] * model.geometry.chord_m]

        guess = [math.sqrt(2.0 * qbar0 / density), elevator0, thrust0]
        solution, _, _, message = fsolve(residuals, guess, full_output=True)
        airspeed, elevator, thrust = map(float, solution)
        if max(abs(r) for r in residuals(solution)) > TRIM_TOLERANCE:
            raise AerostateError(f'trim: no level flight at alpha {math.degrees(alpha):.1f} deg '
                                 f'and altitude {altitude:.0f} m ({message.strip()})')
        max_thrust = self.engine.max_thrust(density)
        if not (0.0 <= thrust <= max_thrust) or abs(elevator) > ELEVATOR.limit:
            raise AerostateError(
                f'trim: level flight at alpha {math.degrees(alpha):.1f} deg needs thrust '
                f'{thrust / 1e3:.1f} kN (0..{max_thrust / 1e3:.1f}) and elevator '
                f'{math.degrees(elevator):.1f} deg (limit {math.degrees(ELEVATOR.limit):.0f})')
        return Trim(altitude=altitude, airspeed=airspeed, alpha=alpha, elevator=elevator,
                    throttle=thrust / max_thrust, thrust=thrust)

    def start(self, trim: Trim):
        """Put the aircraft in the trimmed state, flow states at their steady values."""
        self._set_initial(trim.altitude, trim.airspeed, trim.alpha)
        self.controls = (trim.elevator, 0.0, 0.0)
        self.throttle = trim.throttle
        self.thrust = trim.thrust
        u = Inputs(alpha=trim.alpha, airspeed=trim.airspeed, elevator=trim.elevator)
        self.flow = self.model.steady_state(u)
        self._write_coefficients(self.model.outputs(self.flow, u))
        self.fdm['external_reactions/thrust/magnitude'] = trim.thrust / LBF
        if not self.fdm.run_ic():
            raise AerostateError('JSBSim: could not initialize the flight')
        self.fdm.set_sim_time(0.0)
        self.steps = 0              # the clock is steps/rate_hz (JSBSim's adds up dt)
        self._inputs = None

    # --- stepping -------------------------------------------------------------

    def state(self) -> FlightState:
        fdm = self.fdm
        return FlightState(
            t=self.steps / self.rate_hz, alpha=fdm['aero/alpha-rad'], beta=fdm['aero/beta-rad'],
            airspeed=fdm['velocities/vt-fps'] * FT, p=fdm['velocities/p-aero-rad_sec'],
            q=fdm['velocities/q-aero-rad_sec'], r=fdm['velocities/r-aero-rad_sec'],
            phi=fdm['attitude/phi-rad'], theta=fdm['attitude/theta-rad'],
            psi=fdm['attitude/psi-rad'], altitude=fdm['position/h-sl-ft'] * FT,
            climb_rate=fdm['velocities/h-dot-fps'] * FT, qbar=fdm['aero/qbar-psf'] * PSF)

    def _air_rates(self):
        """(α̇, β̇) from JSBSim's body velocities and accelerations (FGAuxiliary's formulas)."""
        fdm = self.fdm
        u, v, w = (fdm[f'velocities/{c}-aero-fps'] for c in 'uvw')
        du, dv, dw = (fdm[f'accelerations/{c}dot-ft_sec2'] for c in 'uvw')
        uw2 = u * u + w * w
        speed = math.sqrt(uw2 + v * v)
        speed_dot = (u * du + v * dv + w * dw) / speed
        alpha_dot = (u * dw - w * du) / uw2
        beta_dot = (dv * speed - v * speed_dot) / (speed * math.sqrt(uw2))
        return alpha_dot, beta_dot

    def _write_coefficients(self, coefficients: dict):
        for name in COEFFICIENTS:
            self.fdm[f'aerostate/{name}'] = float(coefficients[name])

    def apply(self, command: ControlCommand) -> dict:
        """
        Move the actuators and engine, advance the flow states, apply the loads.

        ``command`` acts over the step that ends at the current state (its
        first call, at t = 0, only records the trim). Returns sample k of the
        history as a dict (see :class:`~aerostate_ros.sim.flight.FlightHistory`).
        """
        fdm, model, dt = self.fdm, self.model, self.dt
        s = self.state()
        density = fdm['atmosphere/rho-slugs_ft3'] * SLUG_FT3
        self.throttle = min(max(command.throttle, 0.0), 1.0)
        if self._inputs is not None:
            self.controls = tuple(servo.advance(position, target, dt) for servo, position, target
                                  in zip(SERVOS, self.controls,
                                         (command.elevator, command.aileron, command.rudder)))
            self.thrust = self.engine.advance(self.thrust, self.throttle, density, dt)
        alpha_dot, beta_dot = self._air_rates()
        u = Inputs(alpha=s.alpha, airspeed=s.airspeed, alpha_dot=alpha_dot, beta=s.beta,
                   beta_dot=beta_dot, p=s.p, q=s.q, r=s.r, elevator=self.controls[0],
                   aileron=self.controls[1], rudder=self.controls[2])
        if self._inputs is not None:
            self.flow = model.step(self.flow, self._inputs, u, dt)
        self._inputs = u
        C = model.outputs(self.flow, u)
        if self.unsteady_loads is not None:
            for name, increment in self.unsteady_loads(self.steps, float(self.flow[0])).items():
                C[name] += increment
        self._write_coefficients(C)
        fdm['external_reactions/thrust/magnitude'] = self.thrust / LBF
        fdm.suspend_integration()
        fdm.run()
        fdm.resume_integration()
        mass = fdm['inertia/mass-slugs']
        rates = model.derivatives(self.flow, u)
        sample = {
            't': s.t, 'alpha': s.alpha, 'beta': s.beta, 'airspeed': s.airspeed,
            'alpha_dot': alpha_dot, 'beta_dot': beta_dot,
            'u': fdm['velocities/u-aero-fps'] * FT, 'v': fdm['velocities/v-aero-fps'] * FT,
            'w': fdm['velocities/w-aero-fps'] * FT, 'p': s.p, 'q': s.q, 'r': s.r,
            'earth_rate': [fdm[f'velocities/{c}i-rad_sec'] - fdm[f'velocities/{c}-rad_sec']
                           for c in 'pqr'],
            'phi': s.phi, 'theta': s.theta, 'psi': s.psi, 'altitude': s.altitude,
            'specific_force': [fdm[f'forces/fb{c}-total-lbs'] / mass * FT for c in 'xyz'],
            'angular_acceleration': [fdm[f'accelerations/{c}dot-rad_sec2'] for c in 'pqr'],
            'elevator': self.controls[0], 'aileron': self.controls[1],
            'rudder': self.controls[2], 'throttle': self.throttle, 'thrust': self.thrust,
            'qbar': s.qbar, 'density': density,
            'x': self.flow[0], 'C_l_vor': self.flow[1],
            'x_dot': rates[0], 'C_l_vor_dot': rates[1],
            'aero_force': [fdm[f'forces/fb{c}-aero-lbs'] * LBF for c in 'xyz'],
            'aero_moment': [fdm[f'moments/{c}-aero-lbsft'] * LBF * FT for c in 'lmn'],
        }
        sample.update({name: float(C[name]) for name in COEFFICIENTS})
        return sample

    def advance(self):
        """Integrate one step with the loads of the last :meth:`apply`."""
        if not self.fdm.run():
            raise AerostateError('JSBSim: the simulation stopped')
        self.steps += 1


class _Recorder:
    """Preallocated arrays for N samples of :meth:`FlightSimulation.apply`."""

    def __init__(self, n: int):
        self.arrays = {name: np.empty(n) for name in _SAMPLE_SCALARS}
        self.arrays.update({name: np.empty((n, 3)) for name in _SAMPLE_VECTORS})

    def record(self, k: int, sample: dict):
        for name, array in self.arrays.items():
            array[k] = sample[name]


def fly(simulation: FlightSimulation, trim: Trim, pilot, n_samples: int, progress=None) -> dict:
    """
    Start at ``trim`` and fly ``n_samples`` steps; ``pilot(state) -> ControlCommand``.

    Returns the sample arrays keyed by
    :class:`~aerostate_ros.sim.flight.FlightHistory` field name.
    ``progress(fraction)`` is called about a hundred times.
    """
    simulation.start(trim)
    recorder = _Recorder(n_samples)
    every = max(1, n_samples // 100)
    for k in range(n_samples):
        sample = simulation.apply(pilot(simulation.state()))
        recorder.record(k, sample)
        if not (np.isfinite(sample['alpha']) and sample['airspeed'] > 1.0):
            raise AerostateError(f"flight: the aircraft departed at t = {sample['t']:.2f} s")
        if k + 1 < n_samples:
            simulation.advance()
        if progress is not None and ((k + 1) % every == 0 or k + 1 == n_samples):
            progress((k + 1) / n_samples)
    return recorder.arrays
