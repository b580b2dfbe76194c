"""
Instrumentation models: a truth history sampled as noisy, biased, jittered sensors.

Seeded and reproducible: every sensor draws from its own stream of
``numpy.random.SeedSequence(seed).spawn(...)``, so a run is a function of
(truth, spec, seed) only. Defaults and their units are in :class:`SensorSpec`.

Sampling. Each sensor samples at its nominal times k/f (k ≥ 1) shifted by a
uniform jitter of ±``stamp_jitter_s`` (less than half a period, so the
stamps of a topic stay strictly increasing). The truth history is
resampled to those stamps with scipy's ``PchipInterpolator`` (piecewise
cubic Hermite, third order on smooth signals, and it neither overshoots
at the corners of rate-limited control inputs nor leaves [0, 1] for x).
The truth topics are the same resampling at exact times k/f_truth.

Air-data boom. The vane and pitot head sit at ``boom_position`` r (body FRD,
from the CG) and see the local air-relative velocity v_boom = v + ω × r; for
a nose boom r = (L, 0, 0) this is w_boom = w − q·L, so α_vane ≈ α − q·L/V.
The α vane measures α_b = atan2(w_b, u_b); the β vane rides on the α vane
and measures β_b = asin(v_b/|v_b|); the pitot-static head measures the
dynamic pressure q̄_b = ½ρ|v_b|², and the air-data computer gives
V = √(2·q̄/ρ) with the true ρ. ``air_data`` carries the velocity rebuilt from
the measured (V, α_b, β_b) as (V cosα cosβ, V sinβ, V sinα cosβ), which is
the velocity at the boom, NOT at the CG: a consumer corrects it with
v_cg = v_boom − ω × r (:func:`aerostate_ros.sim.consistency.air_data_at_cg`).
Its covariance is J·diag(σ_V², σ_α², σ_β²)·Jᵀ, J = ∂v/∂(V, α, β), with
σ_V = σ_q̄/(ρV): the white-noise part only, the constant biases excluded.

IMU at ``imu_position`` r_i (body FRD, from the CG; the CG by default): gyro =
ω + ω_earth + b_g + b_rw(t) + n_g, accelerometer = f + ω̇ × r_i + ω × (ω × r_i) + b_a + n_a,
f the specific force at the CG with gravity not removed (REP-145), body axes. White noise of
density N (unit/√Hz) sampled at f_s has σ = N·√f_s; the constant biases are
drawn once per run from N(0, σ_b²); the gyro bias random walk has density
σ_rw (rad/s/√s).

Control surfaces: positions + white noise. Tunnel balance (tunnel runs
only): the six body coefficients + white noise, NaN where the model does
not describe a component.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
import math

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.sim.truth import TruthHistory
from aerostate_ros.wire.messages import (
    air_data_to_msg,
    coefficients_to_msg,
    controls_to_msg,
    dynamic_pressure_to_msg,
    flow_state_to_msg,
    imu_to_msg,
)
import numpy as np
from scipy.interpolate import PchipInterpolator
import yaml

_DEG = math.pi / 180.0
# Sample counts are rounded with this slack (in samples): a simulator's clock
# accumulates its step and ends a few ulps away from the nominal duration.
CLOCK_TOLERANCE = 1e-6
# SensorSpec fields that are positions (3 numbers, m, body FRD).
_POSITIONS = ('boom_position', 'imu_position')


def _spec(default, key: str, scale: float = 1.0, doc: str = ''):
    """Return a SensorSpec field: SI inside, ``key`` in YAML, YAML value × scale = SI value."""
    return field(default=default, metadata={'key': key, 'scale': scale, 'doc': doc})


@dataclass(frozen=True)
class SensorSpec:
    """
    Sensor characteristics, SI units and radians (YAML keys carry their units).

    The defaults describe flight-test instrumentation: a nose-boom air-data
    head and a tactical-grade IMU. :data:`TUNNEL_SENSORS` is the wind-tunnel
    variant (rig encoder for α/β, tunnel pitot, balance).
    """

    air_data_rate_hz: float = _spec(100.0, 'air_data_rate_hz', doc='vanes and pitot')
    boom_position: tuple = _spec((7.5, 0.0, 0.0), 'boom_position_m',
                                 doc='air-data head from the CG, body FRD')
    vane_noise: float = _spec(0.15 * _DEG, 'vane_noise_deg', _DEG,
                              doc='white noise of each vane, 1 sigma')
    vane_bias_sigma: float = _spec(0.1 * _DEG, 'vane_bias_sigma_deg', _DEG,
                                   doc='constant vane bias drawn per run, 1 sigma')
    dynamic_pressure_noise: float = _spec(50.0, 'dynamic_pressure_noise_pa',
                                          doc='pitot-static white noise, 1 sigma')
    imu_rate_hz: float = _spec(200.0, 'imu_rate_hz')
    imu_position: tuple = _spec((0.0, 0.0, 0.0), 'imu_position_m',
                                doc='IMU from the CG, body FRD')
    gyro_noise_density: float = _spec(0.005 * _DEG, 'gyro_noise_density_deg_s_rthz', _DEG,
                                      doc='angle random walk')
    gyro_bias_sigma: float = _spec(0.05 * _DEG, 'gyro_bias_sigma_deg_s', _DEG,
                                   doc='turn-on bias, 1 sigma, per axis')
    gyro_bias_random_walk: float = _spec(0.001 * _DEG, 'gyro_bias_random_walk_deg_s_rts', _DEG,
                                         doc='bias instability as a random walk')
    accel_noise_density: float = _spec(1.0e-3, 'accel_noise_density_mps2_rthz',
                                       doc='velocity random walk')
    accel_bias_sigma: float = _spec(0.02, 'accel_bias_sigma_mps2',
                                    doc='turn-on bias, 1 sigma, per axis')
    controls_rate_hz: float = _spec(50.0, 'controls_rate_hz')
    control_noise: float = _spec(0.05 * _DEG, 'control_noise_deg', _DEG,
                                 doc='position transducer white noise, 1 sigma')
    balance_rate_hz: float = _spec(200.0, 'balance_rate_hz', doc='tunnel runs only')
    balance_force_noise: float = _spec(0.004, 'balance_force_noise',
                                       doc='C_X, C_Y, C_Z white noise, 1 sigma')
    balance_moment_noise: float = _spec(0.001, 'balance_moment_noise',
                                        doc='C_l, C_m, C_n white noise, 1 sigma')
    stamp_jitter_s: float = _spec(2.0e-4, 'stamp_jitter_s',
                                  doc='uniform timestamp jitter, +/- this')
    truth_rate_hz: float = _spec(100.0, 'truth_rate_hz', doc='truth topics')

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            key = f.metadata['key']
            if f.name in _POSITIONS:
                if len(value) != 3 or not all(math.isfinite(v) for v in value):
                    raise AerostateError(f'sensors.{key}: must be 3 finite numbers (x, y, z)')
                continue
            if not (math.isfinite(value) and value >= 0.0):
                raise AerostateError(
                    f'sensors.{key}: must be a non-negative number, got {value!r}')
            if f.name.endswith('_rate_hz') and not value > 0.0:
                raise AerostateError(f'sensors.{key}: must be positive, got {value!r}')
        fastest = max(self.air_data_rate_hz, self.imu_rate_hz, self.controls_rate_hz,
                      self.balance_rate_hz)
        if not self.stamp_jitter_s < 0.5 / fastest:
            raise AerostateError(f'sensors.stamp_jitter_s: must be below half the shortest '
                                 f'sample interval ({0.5 / fastest:g} s)')

    def with_mapping(self, data, source: str = 'sensors') -> 'SensorSpec':
        """Return a copy with the values of a YAML ``sensors:`` mapping (YAML keys and units)."""
        if data is None:
            return self
        if not isinstance(data, dict):
            raise AerostateError(f'{source}: sensors: expected a mapping')
        by_key = {f.metadata['key']: f for f in fields(self)}
        unknown = sorted(set(data) - set(by_key))
        if unknown:
            raise AerostateError(f"{source}: sensors: unknown key {', '.join(map(str, unknown))} "
                                 f"(known: {', '.join(by_key)})")
        changes = {}
        for key, value in data.items():
            f = by_key[key]
            if f.name in _POSITIONS:
                if (not isinstance(value, (list, tuple)) or len(value) != 3 or not all(
                        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
                    raise AerostateError(f'{source}: sensors.{key}: must be a list of 3 numbers')
                changes[f.name] = tuple(float(v) for v in value)
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise AerostateError(f'{source}: sensors.{key}: must be a number, got {value!r}')
            changes[f.name] = float(value) * f.metadata['scale']
        try:
            return replace(self, **changes)
        except AerostateError as exc:
            raise AerostateError(f'{source}: {exc}') from None

    def to_mapping(self) -> dict:
        """Return the YAML form (YAML keys and units); :meth:`with_mapping` reads it back."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _POSITIONS:
                out[f.metadata['key']] = [float(v) for v in value]
            else:
                out[f.metadata['key']] = float(value) / f.metadata['scale']
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_mapping(), sort_keys=False)

    # -- derived white-noise levels, per sample --------------------------
    @property
    def gyro_noise(self) -> float:
        """σ of one gyro sample, N·√f_s (rad/s)."""
        return self.gyro_noise_density * math.sqrt(self.imu_rate_hz)

    @property
    def accel_noise(self) -> float:
        """σ of one accelerometer sample, N·√f_s (m/s²)."""
        return self.accel_noise_density * math.sqrt(self.imu_rate_hz)

    def airspeed_noise(self, density, airspeed):
        """σ_V = σ_q̄/(ρ·V) of the pitot airspeed, m/s."""
        return self.dynamic_pressure_noise / (np.asarray(density) * np.maximum(airspeed, 1.0))


FLIGHT_SENSORS = SensorSpec()

# Wind tunnel: α (and β on the rolling sting) from the rig's angle encoders at
# the pivot (no boom), the tunnel's pitot-static, and a six-component balance.
TUNNEL_SENSORS = replace(
    FLIGHT_SENSORS, boom_position=(0.0, 0.0, 0.0), vane_noise=0.02 * _DEG,
    vane_bias_sigma=0.02 * _DEG, dynamic_pressure_noise=0.5)


@dataclass(frozen=True)
class SensorErrors:
    """The constant errors drawn for one run (truth about the sensors, for evaluation)."""

    vane_bias: tuple        # (α, β), rad
    gyro_bias: tuple        # (p, q, r) at t = 0, rad/s
    accel_bias: tuple       # m/s²

    def to_mapping(self) -> dict:
        return {'vane_bias_deg': [math.degrees(v) for v in self.vane_bias],
                'gyro_bias_deg_s': [math.degrees(v) for v in self.gyro_bias],
                'accel_bias_mps2': [float(v) for v in self.accel_bias]}


@dataclass
class SensorStreams:
    """The sampled sensor and truth records of one run, per topic, in stamp order."""

    air_data: list
    dynamic_pressure: list
    imu: list
    controls: list
    balance: list
    truth_air_data: list
    truth_flow_state: list
    truth_coefficients: list
    errors: SensorErrors
    spec: SensorSpec

    def messages(self, frame_id: str = records.FRAME_FRD, start_time_s: int = 0):
        """
        Return (stamp_ns, topic, ROS message) of every record, sorted by stamp (then topic).

        A record's time t (from 0, the simulation's start) is stamped
        ``start_time_s`` + t: seconds since the Unix epoch, in integer
        nanoseconds (:func:`shift_stamp`).
        """
        s = self.spec
        gyro_var, accel_var = s.gyro_noise ** 2, s.accel_noise ** 2
        streams = (
            (records.TOPIC_AIR_DATA, self.air_data,
             lambda r: air_data_to_msg(r, frame_id)),
            (records.TOPIC_DYNAMIC_PRESSURE, self.dynamic_pressure,
             lambda r: dynamic_pressure_to_msg(r, frame_id)),
            (records.TOPIC_IMU, self.imu,
             lambda r: imu_to_msg(r, frame_id, gyro_var, accel_var)),
            (records.TOPIC_CONTROLS, self.controls, controls_to_msg),
            (records.TOPIC_TUNNEL_BALANCE, self.balance, coefficients_to_msg),
            (records.TOPIC_TRUTH_AIR_DATA, self.truth_air_data,
             lambda r: air_data_to_msg(r, frame_id)),
            (records.TOPIC_TRUTH_FLOW_STATE, self.truth_flow_state, flow_state_to_msg),
            (records.TOPIC_TRUTH_COEFFICIENTS, self.truth_coefficients,
             coefficients_to_msg),
        )
        out = []
        start_ns = start_time_s * 1_000_000_000
        for order, (topic, items, convert) in enumerate(streams):
            for record in items:
                msg = convert(record)
                out.append((shift_stamp(msg, start_ns), order, topic, msg))
        out.sort(key=lambda item: (item[0], item[1]))
        return [(stamp, topic, msg) for stamp, _, topic, msg in out]


def shift_stamp(msg, start_ns: int) -> int:
    """
    Move a message's header stamp by ``start_ns``; return the new stamp in nanoseconds.

    In integers: a float of seconds since the Unix epoch (~1.7e9) resolves
    only a quarter of a microsecond.
    """
    stamp = msg.header.stamp
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec + start_ns
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
    return ns


def sample_times(rate_hz: float, t_end: float, jitter_s: float, rng) -> np.ndarray:
    """k/f + U(−j, j) for k ≥ 1, all within (0, t_end]."""
    last = int(math.floor((t_end - jitter_s) * rate_hz + CLOCK_TOLERANCE))
    nominal = np.arange(1, last + 1) / rate_hz
    return nominal + rng.uniform(-jitter_s, jitter_s, size=nominal.shape)


class _Resampler:
    """PCHIP resampling of the truth channels the sensors need."""

    def __init__(self, truth: TruthHistory):
        named = (('velocity', truth.velocity), ('rates', truth.rates),
                 ('inertial_rates', truth.rates + truth.earth_rate),
                 ('angular_acceleration', truth.angular_acceleration),
                 ('specific_force', truth.specific_force), ('controls', truth.controls),
                 ('density', truth.density), ('flow_state', truth.flow_state),
                 ('flow_state_rate', truth.flow_state_rate),
                 ('coefficients', truth.coefficients))
        columns = [np.asarray(values, dtype=float).reshape(len(truth.t), -1)
                   for _, values in named]
        self._slices, start = {}, 0
        for (name, _), block in zip(named, columns):
            self._slices[name] = slice(start, start + block.shape[1])
            start += block.shape[1]
        channels = np.hstack(columns)
        # Components a model does not describe are NaN throughout; PCHIP takes the rest.
        self._finite = np.all(np.isfinite(channels), axis=0)
        if np.any(~self._finite & np.any(np.isfinite(channels), axis=0)):
            raise AerostateError('truth history: a channel is NaN only in part of the run')
        self._pchip = PchipInterpolator(truth.t, channels[:, self._finite], axis=0,
                                        extrapolate=False)
        self._start, self._end = float(truth.t[0]), float(truth.t[-1])

    def __call__(self, t) -> dict:
        # A simulator's accumulated clock may end a few ulps short of the nominal end.
        t = np.clip(t, self._start, self._end)
        values = np.full((len(t), len(self._finite)), np.nan)
        values[:, self._finite] = self._pchip(t)
        return {name: values[:, s] for name, s in self._slices.items()}


def air_data_jacobian(airspeed, alpha, beta) -> np.ndarray:
    """J = ∂v/∂(V, α, β) of v = V·(cosα cosβ, sinβ, sinα cosβ); (N, 3, 3)."""
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    V = np.asarray(airspeed, dtype=float)
    zero = np.zeros_like(ca)
    return np.stack((
        np.stack((ca * cb, -V * sa * cb, -V * ca * sb), axis=-1),
        np.stack((sb, zero, V * cb), axis=-1),
        np.stack((sa * cb, V * ca * cb, -V * sa * sb), axis=-1),
    ), axis=-2)


def synthesize_sensors(truth: TruthHistory, spec: SensorSpec, seed: int,
                       balance: bool = False) -> SensorStreams:
    """Sample ``truth`` with the sensors of ``spec``; ``balance`` adds the tunnel balance."""
    (bias_rng, air_rng, imu_rng, ctrl_rng, bal_rng, stamp_rng) = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6))
    errors = SensorErrors(
        vane_bias=tuple(bias_rng.normal(0.0, spec.vane_bias_sigma, 2)),
        gyro_bias=tuple(bias_rng.normal(0.0, spec.gyro_bias_sigma, 3)),
        accel_bias=tuple(bias_rng.normal(0.0, spec.accel_bias_sigma, 3)))
    resample = _Resampler(truth)
    t_end = float(truth.t[-1])
    jitter = spec.stamp_jitter_s

    # air data at the boom
    t_air = sample_times(spec.air_data_rate_hz, t_end, jitter, stamp_rng)
    at = resample(t_air)
    boom = np.asarray(spec.boom_position, dtype=float)
    v_boom = at['velocity'] + np.cross(at['rates'], boom)
    speed_boom = np.linalg.norm(v_boom, axis=1)
    density = at['density'][:, 0]
    n = len(t_air)
    alpha_m = (np.arctan2(v_boom[:, 2], v_boom[:, 0]) + errors.vane_bias[0]
               + air_rng.normal(0.0, spec.vane_noise, n))
    beta_m = (np.arcsin(np.clip(v_boom[:, 1] / speed_boom, -1.0, 1.0)) + errors.vane_bias[1]
              + air_rng.normal(0.0, spec.vane_noise, n))
    qbar_m = 0.5 * density * speed_boom ** 2 + air_rng.normal(0.0, spec.dynamic_pressure_noise, n)
    airspeed_m = np.sqrt(2.0 * np.maximum(qbar_m, 0.0) / density)
    jac = air_data_jacobian(airspeed_m, alpha_m, beta_m)
    sigma_v = spec.airspeed_noise(density, airspeed_m)
    noise = np.zeros((n, 3, 3))
    noise[:, 0, 0] = sigma_v ** 2
    noise[:, 1, 1] = noise[:, 2, 2] = spec.vane_noise ** 2
    covariance = jac @ noise @ np.transpose(jac, (0, 2, 1))
    air_data = [records.AirData.from_angles(float(t), float(V), float(a), float(b), cov)
                for t, V, a, b, cov in zip(t_air, airspeed_m, alpha_m, beta_m, covariance)]
    q_variance = spec.dynamic_pressure_noise ** 2
    dynamic_pressure = [records.DynamicPressure(float(t), float(q), q_variance)
                        for t, q in zip(t_air, qbar_m)]

    # IMU at its position (the CG by default)
    t_imu = sample_times(spec.imu_rate_hz, t_end, jitter, stamp_rng)
    it = resample(t_imu)
    m = len(t_imu)
    dt = np.diff(np.concatenate(([0.0], t_imu)))
    walk = np.cumsum(imu_rng.normal(0.0, 1.0, (m, 3)) * spec.gyro_bias_random_walk
                     * np.sqrt(dt)[:, None], axis=0)
    gyro = (it['inertial_rates'] + np.asarray(errors.gyro_bias) + walk
            + imu_rng.normal(0.0, spec.gyro_noise, (m, 3)))
    lever = np.broadcast_to(np.asarray(spec.imu_position, dtype=float), (m, 3))
    rates = it['rates']
    at_imu = (it['specific_force'] + np.cross(it['angular_acceleration'], lever)
              + np.cross(rates, np.cross(rates, lever)))
    accel = at_imu + np.asarray(errors.accel_bias) + imu_rng.normal(0.0, spec.accel_noise, (m, 3))
    imu = [records.ImuSample(float(t), w, a) for t, w, a in zip(t_imu, gyro, accel)]

    # control-surface positions
    t_ctrl = sample_times(spec.controls_rate_hz, t_end, jitter, stamp_rng)
    ct = resample(t_ctrl)
    surfaces = ct['controls'] + ctrl_rng.normal(0.0, spec.control_noise, (len(t_ctrl), 3))
    controls = [records.Controls(float(t), *map(float, c)) for t, c in zip(t_ctrl, surfaces)]

    # tunnel balance
    balance_records = []
    if balance:
        t_bal = sample_times(spec.balance_rate_hz, t_end, jitter, stamp_rng)
        bt = resample(t_bal)
        sigma = np.array([spec.balance_force_noise] * 3 + [spec.balance_moment_noise] * 3)
        measured = bt['coefficients'] + bal_rng.normal(0.0, 1.0, (len(t_bal), 6)) * sigma
        balance_records = [records.Coefficients(float(t), c) for t, c in zip(t_bal, measured)]

    # truth at exact times
    last = int(math.floor(t_end * spec.truth_rate_hz + CLOCK_TOLERANCE))
    t_truth = np.arange(last + 1) / spec.truth_rate_hz
    tt = resample(t_truth)
    names = truth.flow_state_names
    truth_air = [records.AirData(float(t), v, np.zeros((3, 3)))
                 for t, v in zip(t_truth, tt['velocity'])]
    truth_flow = [records.FlowStateTruth(float(t), names, x, xd)
                  for t, x, xd in zip(t_truth, tt['flow_state'], tt['flow_state_rate'])]
    truth_coeff = [records.Coefficients(float(t), c) for t, c in zip(t_truth, tt['coefficients'])]
    return SensorStreams(air_data, dynamic_pressure, imu, controls, balance_records,
                         truth_air, truth_flow, truth_coeff, errors, spec)


__all__ = ['FLIGHT_SENSORS', 'SensorErrors', 'SensorSpec', 'SensorStreams', 'TUNNEL_SENSORS',
           'air_data_jacobian', 'sample_times', 'synthesize_sensors']
