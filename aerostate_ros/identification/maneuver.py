"""
A recorded maneuver reduced to the model's inputs and the measured coefficients.

:func:`read_maneuver` reads the sensor topics of a bag (never its truth
topics), with one :class:`Instruments` description of the aircraft's
sensors (mounting, topics, joint names, density) that comes from the
estimator's parameter file (:meth:`Instruments.from_settings`); no bag
metadata is needed. Where a bag carries this project's ``sensor_spec``
metadata, a boom position that differs from the description is reported
(:func:`metadata_conflicts`), never used silently.

The bag is read as the estimator reads it: through the input registry
(:mod:`aerostate_ros.inputs`) and the node's CDR converters, so topics,
types, frames, joints and value checks are those of the node. Topics: an
input's topic in the description, relative (``imu``) or absolute
(``/imu``), the two spellings being the same topic of a bag; other topics
are ignored. IMU samples in ``base_link_frd`` or ``base_link`` are body
axes; in the description's IMU frame they are rotated to the body axes and
the accelerometer's lever-arm terms ω̇ × r + ω × (ω × r) are taken out
(ω and ω̇ smoothed as in the reduction). The dynamic pressure comes from
``air_data/dynamic_pressure`` when the bag has it, else
q̄ = ½ρV² at the air-data head with ρ = p/(R·T) from the static pressure
and temperature topics when the bag has both, else the description's
density. A thrust topic's force is subtracted in the reduction (C_m still
carries the thrust moment).

Rates are measured from the stamps (median interval) and every window is
in seconds (:data:`ANGLE_RATE_WINDOW_S`, :data:`BETA_RATE_WINDOW_S`, the
reduction's ``window_s``). A window given explicitly that spans fewer
samples than its Savitzky–Golay fit needs is refused in one line naming the
topic, its measured rate and the setting; a default window is widened to
the shortest that the rate allows, and :attr:`Maneuver.notes` says so. The
fit grid is the IMU samples, decimated to at most ``fit_rate_hz``;
:attr:`Maneuver.notes` says when the fit runs at a rate below the data's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import math
from pathlib import Path

from aerostate_ros import records
from aerostate_ros.bag import BagReader, seconds_since_start
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.validation import InputValidator
from aerostate_ros.inputs import BY_RECORD, INPUTS, read_records, record_problem
from aerostate_ros.model.aircraft import Aircraft, COEFFICIENTS
from aerostate_ros.model.base import INPUT_NAMES
from aerostate_ros.sim.consistency import (
    DEFAULT_WINDOW_S,
    measured_coefficients,
    POLYORDER,
    smooth,
)
from aerostate_ros.sim.sensors import SensorSpec
from aerostate_ros.wire.fields import Mounting, rotation_from_rpy
from aerostate_ros.yaml_files import load_text
import numpy as np

# The coefficients the model is fitted to (a subset may enter the cost).
MEASURED_COEFFICIENTS = ('C_Z', 'C_m', 'C_l')
FIT_RATE_HZ = 50.0
ANGLE_RATE_WINDOW_S = 0.2
BETA_RATE_WINDOW_S = 0.4
MIN_MESSAGES = 20
BODY_FRAMES = (records.FRAME_FRD, records.FRAME_FLU)


def _vector(value, what: str) -> tuple:
    if value is None:
        return (0.0, 0.0, 0.0)
    values = tuple(float(v) for v in value)
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise AerostateError(f'{what}: must be 3 finite numbers')
    return values


@dataclass(frozen=True)
class Instruments:
    """
    The aircraft's sensors as identification needs them (SI, body FRD).

    ``boom_position``: the air-data head from the CG; ``imu_frame``: a
    frame_id in which IMU messages come in the IMU's own axes (None: only
    the body frames), ``imu_rotation_rpy``: roll, pitch, yaw (z-y-x, rad) of
    those axes in the body frame FRD, so that v_frd = R·v_imu;
    ``imu_position``: the IMU from the CG; ``topics``: input name → topic;
    ``joints``: control surface → joint name; ``density``: ρ (kg/m³) when
    the bag has neither dynamic pressure nor static pressure and
    temperature.
    """

    boom_position: tuple = (0.0, 0.0, 0.0)
    imu_frame: str | None = None
    imu_rotation_rpy: tuple = (0.0, 0.0, 0.0)
    imu_position: tuple = (0.0, 0.0, 0.0)
    density: float = 1.225
    topics: dict = field(default_factory=lambda: {e.name: e.default_topic for e in INPUTS})
    joints: dict = field(default_factory=lambda: {n: n for n in records.CONTROL_NAMES})
    source: str = 'instruments'

    @classmethod
    def from_settings(cls, settings, source: str = 'parameter file') -> 'Instruments':
        """Read the description in an estimator parameter file (:class:`EstimatorSettings`)."""
        default = cls()
        boom = getattr(settings, 'air_data_lever_arm_m', None)
        if boom is None:
            boom = getattr(settings, 'boom_position_m', None)
        topics = dict(default.topics)
        for name in topics:
            topics[name] = getattr(settings, f'{name}_topic', None) or topics[name]
        joints = {n: getattr(settings, f'{n}_joint', None) or n for n in records.CONTROL_NAMES}
        rpy = getattr(settings, 'imu_rotation_rpy_deg', None)
        return cls(boom_position=_vector(boom, f'{source}: air-data head position'),
                   imu_frame=getattr(settings, 'imu_frame_id', None) or None,
                   imu_rotation_rpy=tuple(math.radians(a) for a in _vector(
                       rpy, f'{source}: imu_rotation_rpy_deg')),
                   imu_position=_vector(getattr(settings, 'imu_lever_arm_m', None),
                                        f'{source}: imu_lever_arm_m'),
                   density=float(getattr(settings, 'density_kgpm3', default.density)),
                   topics=topics, joints=joints, source=source)

    @property
    def imu_rotation(self) -> np.ndarray:
        """R with v_frd = R·v_imu (z-y-x roll, pitch, yaw)."""
        return rotation_from_rpy(*self.imu_rotation_rpy)

    def mounting(self) -> Mounting:
        """Return the frames and joint names for the node's converters (a ``Mounting``)."""
        frames = {} if self.imu_frame is None else {'imu': (self.imu_frame, self.imu_rotation)}
        return Mounting(frames, tuple(self.joints[n] for n in records.CONTROL_NAMES))

    def settings(self):
        """Return estimator settings with this description's topics (for the input registry)."""
        from aerostate_ros.estimation.settings import EstimatorSettings
        return EstimatorSettings.default().with_changes(
            **{f'{name}_topic': topic for name, topic in self.topics.items()})


def metadata_conflicts(metadata: dict, instruments: Instruments) -> list:
    """Name where this project's ``sensor_spec`` metadata disagrees with the description."""
    text = metadata.get('sensor_spec')
    if text is None:
        return []
    spec = SensorSpec().with_mapping(load_text(text, 'bag metadata sensor_spec'),
                                     source='bag metadata')
    out = []
    for name, recorded, described in (('air-data head position', spec.boom_position,
                                       instruments.boom_position),
                                      ('IMU position', spec.imu_position,
                                       instruments.imu_position)):
        if not np.allclose(recorded, described, atol=1e-6):
            out.append(f'{name}: the bag metadata says {list(recorded)} m, {instruments.source} '
                       f'{list(described)} m; using {instruments.source}')
    return out


@dataclass
class Maneuver:
    """One bag reduced to the model's inputs and the measured coefficients, on the fit grid."""

    source: str
    sha256: str
    description: str
    t: np.ndarray               # seconds since the bag's start
    inputs: dict               # input name → (N,) array (the fields of Inputs)
    measured: np.ndarray       # (N, 3): MEASURED_COEFFICIENTS
    dynamic_pressure: np.ndarray   # (N,) q̄ at the CG, Pa
    rates_hz: dict = field(default_factory=dict)     # topic → measured rate
    fit_rate_hz: float = math.nan
    notes: list = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def measured_rate(t) -> float:
    """Return the samples per second of the median stamp interval."""
    return 1.0 / float(np.median(np.diff(t)))


def window_for(window_s, default_s: float, rate_hz: float, topic: str, setting: str,
               notes: list) -> float:
    """
    Choose a smoothing window in seconds that spans the 5 samples a Savitzky–Golay fit needs.

    ``window_s`` given (not None) and too short: one-line error naming the
    topic, its rate and the setting. The default too short: widened, with a note.
    """
    needed = POLYORDER + 2            # odd, more than the cubic's order (consistency.smooth)
    span = needed / rate_hz
    chosen = default_s if window_s is None else window_s
    if int(round(chosen * rate_hz)) | 1 >= needed:
        return chosen
    if window_s is not None:
        raise AerostateError(f'{setting}: {window_s:g} s spans fewer than {needed} samples of '
                             f'{topic} at its measured {rate_hz:.4g} Hz (needs at least '
                             f'{span:.3g} s)')
    notes.append(f'{topic} at {rate_hz:.4g} Hz: {setting} widened from {default_s:g} s to '
                 f'{span:.3g} s ({needed} samples)')
    return span


# Conversion problems that say the description does not fit the bag (not a bad message).
_DESCRIPTION_REASONS = ('unknown_frame', 'missing_name', 'wrong_length')


def _read_records(reader: BagReader, instruments: Instruments, source: str) -> tuple:
    """
    Return (input name -> its records in stamp order, notes) of a bag's input topics.

    Read through the input registry and the node's CDR converters
    (:func:`aerostate_ros.inputs.read_records`) with the description's
    topics, IMU frame and joint names. A message the description does not
    fit (its frame, its joints) is an error; one with an invalid value
    (non-finite, beyond the instrument's range, a bad variance) is left out
    and counted in a note.
    """
    validator = InputValidator(instruments.settings(), mounting=instruments.mounting())
    by_input = {}
    dropped = {}
    for record in read_records(reader, validator, source=source):
        name = BY_RECORD[type(record)].name
        problem = record_problem(record, validator.limits)
        if problem is not None:
            dropped.setdefault(name, {}).setdefault(problem[0], 0)
            dropped[name][problem[0]] += 1
            continue
        by_input.setdefault(name, []).append(record)
    for name, rejected in validator.rejections.items():
        for reason in _DESCRIPTION_REASONS:
            if rejected.by_reason.get(reason):
                raise AerostateError(
                    f'{source}: {rejected.by_reason[reason]} {name} messages do not fit '
                    f'{instruments.source} ({reason}; last: {rejected.last})')
        for reason, count in rejected.by_reason.items():
            dropped.setdefault(name, {}).setdefault(reason, 0)
            dropped[name][reason] += count
    notes = [f"{name}: left out {', '.join(f'{n} {r}' for r, n in reasons.items())}"
             for name, reasons in dropped.items()]
    for name in ('imu', 'air_data', 'controls'):
        count = len(by_input.get(name, ()))
        if count < MIN_MESSAGES:
            raise AerostateError(f'{source}: topic {instruments.topics[name]} ({name}) has '
                                 f'{count} usable messages, too few to fit')
    for name, got in by_input.items():
        steps = np.diff([r.t for r in got])
        if not np.all(steps > 0.0):     # rates, filters and interpolation need increasing t
            raise AerostateError(
                f'{source}: topic {instruments.topics.get(name, name)}: '
                f'{int(np.count_nonzero(steps <= 0.0))} of {len(got)} messages repeat or '
                'precede an earlier stamp; the fit needs stamps that increase on each topic')
    return by_input, notes


def _times(got, start_ns: int) -> np.ndarray:
    """Return the records' stamps in seconds since the bag's start (``start_ns``)."""
    return seconds_since_start([r.t for r in got], start_ns)


def _take_out_lever_arm(t, accel, gyro, position, window_s):
    """Specific force at the CG from the accelerometer at ``position``: f − ω̇×r − ω×(ω×r)."""
    if not np.any(position):
        return accel
    r = np.broadcast_to(np.asarray(position, dtype=float), accel.shape)
    rates = smooth(t, gyro, window_s)
    rates_dot = smooth(t, gyro, window_s, deriv=1)
    return accel - np.cross(rates_dot, r) - np.cross(rates, np.cross(rates, r))


def _dynamic_pressure(data, t_air, velocity, instruments, notes, start_ns):
    """q̄ at the air-data head at ``t_air``: its topic, else ½ρV² (module docstring)."""
    if data.get('dynamic_pressure'):
        return np.interp(t_air, _times(data['dynamic_pressure'], start_ns),
                         [r.pascal for r in data['dynamic_pressure']])
    speed2 = np.sum(velocity ** 2, axis=1)
    if data.get('static_pressure') and data.get('temperature'):
        pressure = np.interp(t_air, _times(data['static_pressure'], start_ns),
                             [r.pascal for r in data['static_pressure']])
        kelvin = np.interp(t_air, _times(data['temperature'], start_ns),
                           [r.kelvin for r in data['temperature']])
        notes.append('dynamic pressure: 1/2 rho V^2, rho from the static pressure and '
                     'temperature topics')
        return 0.5 * records.air_density(pressure, kelvin) * speed2
    notes.append(f'dynamic pressure: 1/2 rho V^2 with the density {instruments.density:g} kg/m^3 '
                 f'of {instruments.source} (no dynamic-pressure, static-pressure or '
                 'temperature topic)')
    return 0.5 * instruments.density * speed2


def read_maneuver(path, model: Aircraft, instruments: Instruments | None = None,
                  fit_rate_hz: float = FIT_RATE_HZ, window_s: float | None = None) -> Maneuver:
    """
    Reduce a bag's sensor topics (not its truth) to model inputs and measured coefficients.

    ``instruments`` describes the sensors (default: the packaged estimator
    parameter file's description); ``window_s`` is the reduction's
    smoothing window (default 0.1 s, widened at low rates, module docstring).
    """
    path = Path(path)
    source = str(path)
    if instruments is None:
        from aerostate_ros.estimation.settings import EstimatorSettings
        instruments = Instruments.from_settings(EstimatorSettings.default(),
                                                source='the packaged parameter file')
    if not path.is_file():
        raise AerostateError(f'{path}: bag not found')
    with BagReader(path) as reader:
        metadata = reader.metadata()
        start_ns = reader.start_time_ns()
        data, read_notes = _read_records(reader, instruments, source)
    notes = [f'{source}: {line}' for line in metadata_conflicts(metadata, instruments)
             + read_notes]
    t_imu = _times(data['imu'], start_ns)
    gyro = np.array([r.angular_velocity for r in data['imu']])
    accel = np.array([r.linear_acceleration for r in data['imu']])
    t_air = _times(data['air_data'], start_ns)
    velocity = np.array([r.velocity for r in data['air_data']])
    t_c = _times(data['controls'], start_ns)
    surfaces = np.array([[getattr(r, n) for n in records.CONTROL_NAMES]
                         for r in data['controls']])
    topics = instruments.topics
    rates = {topics['imu']: measured_rate(t_imu), topics['air_data']: measured_rate(t_air),
             topics['controls']: measured_rate(t_c)}
    local = []
    slowest = min(rates[topics['imu']], rates[topics['air_data']])
    slow_topic = topics['imu'] if slowest == rates[topics['imu']] else topics['air_data']
    window = window_for(window_s, DEFAULT_WINDOW_S, slowest, slow_topic, '--window-s', local)
    alpha_window = window_for(None, ANGLE_RATE_WINDOW_S, rates[topics['imu']], topics['imu'],
                              'ANGLE_RATE_WINDOW_S', local)
    beta_window = window_for(None, BETA_RATE_WINDOW_S, rates[topics['imu']], topics['imu'],
                             'BETA_RATE_WINDOW_S', local)
    accel = _take_out_lever_arm(t_imu, accel, gyro, instruments.imu_position, window)
    qbar = _dynamic_pressure(data, t_air, velocity, instruments, local, start_ns)
    thrust = None
    if data.get('thrust'):
        t_thrust = _times(data['thrust'], start_ns)
        thrust = np.column_stack([np.interp(t_imu, t_thrust, [r.force[i] for r in data['thrust']])
                                  for i in range(3)])
        local.append('thrust: its force subtracted (C_m still carries its moment)')
    reduced = measured_coefficients(t_imu, gyro, accel, t_air, velocity, qbar, model.geometry,
                                    model.mass, instruments.boom_position, thrust=thrust,
                                    window_s=window)
    alpha_dot = smooth(t_imu, reduced.alpha, alpha_window, deriv=1)
    beta_dot = smooth(t_imu, reduced.beta, beta_window, deriv=1, polyorder=1)
    controls = {name: np.interp(t_imu, t_c, surfaces[:, i])
                for i, name in enumerate(records.CONTROL_NAMES)}

    # Both ends lose the filters' edge fits (at least half of each window).
    edge = max(alpha_window, 0.5 * beta_window)
    start, stop = t_imu[0] + edge, t_imu[-1] - edge
    imu_rate = rates[topics['imu']]
    stride = max(1, int(round(imu_rate / fit_rate_hz)))
    keep = np.flatnonzero((t_imu >= start) & (t_imu <= stop))[::stride]
    if len(keep) < MIN_MESSAGES:
        raise AerostateError(f"{source}: {len(keep)} IMU samples after the filters' edges, "
                             'too few to fit')
    fit_rate = imu_rate / stride
    if stride > 1:
        local.append(f'fit at {fit_rate:.4g} Hz: 1 in {stride} samples of {topics["imu"]} at '
                     f'{imu_rate:.4g} Hz (fit_rate_hz {fit_rate_hz:g})')
    fields = dict(alpha=reduced.alpha, airspeed=reduced.airspeed, alpha_dot=alpha_dot,
                  beta=reduced.beta, beta_dot=beta_dot, p=reduced.rates[:, 0],
                  q=reduced.rates[:, 1], r=reduced.rates[:, 2], **controls)
    arrays = {name: np.asarray(fields[name], dtype=float)[keep] for name in INPUT_NAMES}
    columns = [COEFFICIENTS.index(name) for name in MEASURED_COEFFICIENTS]
    description = ', '.join(f'{k} {metadata[k]}' for k in ('preset', 'seed') if k in metadata)
    notes += [f'{source}: {line}' for line in local]
    return Maneuver(source, hashlib.sha256(path.read_bytes()).hexdigest(), description,
                    t_imu[keep], arrays, reduced.coefficients[keep][:, columns],
                    reduced.dynamic_pressure[keep], rates, fit_rate, notes)


__all__ = ['ANGLE_RATE_WINDOW_S', 'BETA_RATE_WINDOW_S', 'FIT_RATE_HZ', 'Instruments',
           'MEASURED_COEFFICIENTS', 'Maneuver', 'measured_rate', 'metadata_conflicts',
           'read_maneuver', 'window_for']
