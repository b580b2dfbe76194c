"""
Simulated flight tests: the truth history of a named maneuver.

:func:`simulate_flight` trims the generic fighter (``config/``) in JSBSim,
lets a preset's pilot fly the maneuver (:data:`FLIGHT_PRESETS`,
:mod:`aerostate_ros.sim.flight_maneuvers`) and returns the truth,
:class:`FlightHistory`, sampled at every simulation step. The coupling of
JSBSim and the Goman–Khrabrov model is described in
:mod:`aerostate_ros.sim.flight_jsbsim`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import COEFFICIENTS
from aerostate_ros.model.base import Inputs
from aerostate_ros.model.config import load_model
from aerostate_ros.sim.flight_jsbsim import FlightSimulation, fly
from aerostate_ros.sim.flight_maneuvers import FLIGHT_PRESETS, FlightPreset, PilotVariation
from aerostate_ros.sim.model_error import truth_model
import numpy as np

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'generic_fighter.yaml'


@dataclass
class FlightHistory:
    """
    Truth of one simulated flight, sampled at every simulation step.

    Every array has one entry per sample ``t`` = k/``rate_hz`` (s); vectors
    are (N, 3) arrays. ``mass_kg`` and the reference geometry (``area_m2``,
    ``chord_m``, ``span_m``) are the configuration's (and JSBSim's). Units SI, angles rad, body
    axes FRD (``base_link_frd``, PX4/MAVROS); coefficients in the aerospace body
    convention (Goman & Khrabrov 1994, Eqs. 13, 14). There is no wind or
    turbulence, so air-relative and Earth-relative velocities coincide.

    Sample k is self-consistent: the coefficients are the library's outputs
    for the flow state and inputs of sample k, and ``specific_force``,
    ``angular_acceleration`` are JSBSim's accelerations at that state with
    those coefficients applied.

    Fields:

    * ``alpha``, ``beta`` — α = atan2(w, u), β = asin(v/V);
      ``airspeed`` V = |(u, v, w)|; ``u``, ``v``, ``w`` the velocity of the
      CG relative to the air mass in body axes (m/s).
    * ``alpha_dot``, ``beta_dot`` — the α̇, β̇ the aerodynamic model used:
      kinematic rates from JSBSim's body accelerations with the previous
      step's coefficients (:mod:`aerostate_ros.sim.flight_jsbsim`; the
      aerodynamic part lags one step, 1/``rate_hz``).
    * ``p``, ``q``, ``r`` — body rates relative to the Earth (= to the air
      mass), rad/s. An ideal gyro reads these plus Earth's rotation
      (≤ 7.3e-5 rad/s, ``earth_rate`` holds it in body axes).
    * ``phi``, ``theta``, ``psi`` — Euler angles (ZYX) of the body relative
      to the local NED frame; ``altitude`` above sea level (m). When the nose
      passes the vertical (θ → 90°, e.g. in ``pitch_up_90``) φ and ψ jump by
      180° as the Euler angles require; the attitude itself is continuous.
    * ``specific_force`` — f = a_inertial − g at the CG (m/s², gravity not
      removed, what an ideal accelerometer at the CG reads, REP-145):
      the total non-gravitational body force over the mass, so that
      m·f = q̄S·(C_X, C_Y, C_Z) + (T, 0, 0).
    * ``angular_acceleration`` — (ṗ, q̇, ṙ), rad/s², from JSBSim's Euler
      equations in the inertial rates ω_i = ω + Ω_earth:
      J·ω̇_i = M − ω_i×Jω_i, ω̇ = ω̇_i + ω_i×Ω_earth (J from the mass fields).
    * ``elevator``, ``aileron``, ``rudder`` — actuator positions (rad;
      elevator trailing edge down, aileron right roll, rudder left yaw
      positive); ``throttle`` the pilot's command in [0, 1] and ``thrust`` T
      (N, along +x through the CG, lagging the throttle by the engine's 1 s
      spool time constant). C_X measured = (m·f_x − T)/(q̄S).
    * ``qbar`` dynamic pressure ½ρV² (Pa), ``density`` ρ (kg/m³).
    * ``x``, ``C_l_vor`` — the flow states (Eqs. 3, 10) and ``x_dot``,
      ``C_l_vor_dot`` their rates (1/s), from the model at sample k.
    * ``C_X`` … ``C_n`` — the six coefficients of sample k.
    * ``aero_force`` (N), ``aero_moment`` (N·m) — JSBSim's applied
      aerodynamic loads read back from its force model, body axes, about
      the CG.
    """

    preset: str
    seed: int | None
    config_path: str
    rate_hz: float
    mass_kg: float
    area_m2: float
    chord_m: float
    span_m: float
    t: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    airspeed: np.ndarray
    alpha_dot: np.ndarray
    beta_dot: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray
    p: np.ndarray
    q: np.ndarray
    r: np.ndarray
    earth_rate: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    psi: np.ndarray
    altitude: np.ndarray
    specific_force: np.ndarray
    angular_acceleration: np.ndarray
    elevator: np.ndarray
    aileron: np.ndarray
    rudder: np.ndarray
    throttle: np.ndarray
    thrust: np.ndarray
    qbar: np.ndarray
    density: np.ndarray
    x: np.ndarray
    C_l_vor: np.ndarray
    x_dot: np.ndarray
    C_l_vor_dot: np.ndarray
    C_X: np.ndarray
    C_Y: np.ndarray
    C_Z: np.ndarray
    C_l: np.ndarray
    C_m: np.ndarray
    C_n: np.ndarray
    aero_force: np.ndarray
    aero_moment: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    @property
    def coefficients(self) -> np.ndarray:
        """(N, 6) array in COEFFICIENTS order (C_X, C_Y, C_Z, C_l, C_m, C_n)."""
        return np.column_stack([getattr(self, name) for name in COEFFICIENTS])

    @property
    def flow_states(self) -> np.ndarray:
        """(N, 2) array of (x, C_l_vor), the Aircraft model's state order."""
        return np.column_stack([self.x, self.C_l_vor])

    @property
    def body_rates(self) -> np.ndarray:
        return np.column_stack([self.p, self.q, self.r])

    @property
    def air_velocity(self) -> np.ndarray:
        return np.column_stack([self.u, self.v, self.w])

    def model_inputs(self) -> Inputs:
        """Return the aerodynamic model's inputs of every sample, as an Inputs of arrays."""
        return Inputs(alpha=self.alpha, airspeed=self.airspeed, alpha_dot=self.alpha_dot,
                      beta=self.beta, beta_dot=self.beta_dot, p=self.p, q=self.q, r=self.r,
                      elevator=self.elevator, aileron=self.aileron, rudder=self.rudder)


def get_flight_preset(name: str) -> FlightPreset:
    if name not in FLIGHT_PRESETS:
        raise AerostateError(f'unknown flight preset {name!r}; known: '
                             + ', '.join(sorted(FLIGHT_PRESETS)))
    return FLIGHT_PRESETS[name]


def simulate_flight(preset_name: str, duration: float | None = None, seed: int | None = None,
                    config_path=DEFAULT_CONFIG, rate_hz: float = 400.0,
                    progress=None, model_error=None) -> FlightHistory:
    """
    Fly preset ``preset_name`` and return its truth history.

    ``duration`` (s) defaults to the preset's; ``seed`` (None or a
    non-negative integer) varies the pilot slightly
    (:class:`~aerostate_ros.sim.flight_maneuvers.PilotVariation`), the same
    seed giving the same history; ``config_path`` is an aircraft
    configuration with a JSBSim definition in ``aerostate_ros/sim/aircraft``;
    ``rate_hz`` is the simulation and sample rate; ``progress(fraction)`` is
    called as the flight proceeds. ``model_error``
    (:class:`~aerostate_ros.sim.model_error.ModelError`, its seed resolved)
    makes the truth differ from the configuration: the aircraft flown, its
    pilot's feedforward and the recorded coefficients are the truth's
    (:func:`~aerostate_ros.sim.model_error.truth_model`).
    """
    preset = get_flight_preset(preset_name)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise AerostateError(f'seed: must be a non-negative integer, got {seed!r}')
    duration = preset.default_duration_s if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > 0.0):
        raise AerostateError(f'duration: must be a positive number of seconds, got {duration!r}')
    model = load_model(config_path)
    loads = None
    if model_error is not None:
        truth = truth_model(model, model_error, rate_hz)
        model, loads = truth.aircraft, truth.buffet
    simulation = FlightSimulation(model, rate_hz, unsteady_loads=loads)
    trim = simulation.trim(preset.altitude_m, math.radians(preset.trim_alpha_deg))
    pilot = preset.make_pilot(trim, model, PilotVariation(seed))
    n_samples = int(round(duration * simulation.rate_hz)) + 1
    arrays = fly(simulation, trim, pilot, n_samples, progress)
    return FlightHistory(preset=preset.name, seed=seed, config_path=str(config_path),
                         rate_hz=simulation.rate_hz, mass_kg=model.mass.mass_kg,
                         area_m2=model.geometry.area_m2, chord_m=model.geometry.chord_m,
                         span_m=model.geometry.span_m, **arrays)


__all__ = ['DEFAULT_CONFIG', 'FLIGHT_PRESETS', 'FlightHistory', 'FlightPreset',
           'get_flight_preset', 'simulate_flight']
