"""
A recorded maneuver reduced to the model's inputs and the measured coefficients.

:func:`read_maneuver` reads the sensor topics of a bag (never its truth
topics), with one :class:`Instruments` description of the aircraft's
sensors (mounting, topics, joint names, density) that comes from the
estimator's parameter file (:meth:`Instruments.from_settings`); no bag
metadata is needed. Where a bag carries this project's ``sensor_spec``
metadata, a boom position that differs from the description is reported
(:func:`metadata_conflicts`), never used silently.

Topics: an input's topic in the description, relative (``imu``) or absolute
(``/imu``), the two spellings being the same topic of a bag; other topics
are ignored. IMU samples in ``base_link_frd`` or ``base_link`` are body
axes; in the description's IMU frame they are rotated to the body axes and
the accelerometer's lever-arm terms ω̇ × r + ω × (ω × r) are taken out
(ω and ω̇ smoothed as in the reduction). The dynamic pressure comes from
``air_data/dynamic_pressure`` when the bag has it, else
q̄ = ½ρV² at the air-data head with ρ = p/(R·T) from the static pressure
and temperature topics when the bag has both, else the description's
density.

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
from aerostate_ros.bag import BagReader
from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft, COEFFICIENTS
from aerostate_ros.model.base import INPUT_NAMES
from aerostate_ros.sim.consistency import (
    DEFAULT_WINDOW_S,
    measured_coefficients,
    POLYORDER,
    smooth,
)
from aerostate_ros.sim.recorded import SPECIFIC_GAS_CONSTANT
from aerostate_ros.sim.sensors import SensorSpec
from aerostate_ros.yaml_files import load_text
import numpy as np
from scipy.spatial.transform import Rotation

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
    topics: dict = field(default_factory=lambda: {
        'imu': records.TOPIC_IMU, 'air_data': records.TOPIC_AIR_DATA,
        'dynamic_pressure': records.TOPIC_DYNAMIC_PRESSURE,
        'controls': records.TOPIC_CONTROLS,
        'static_pressure': 'air_data/static_pressure',
        'temperature': 'air_data/temperature'})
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
        for name in ('imu', 'air_data', 'dynamic_pressure', 'controls'):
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
        return Rotation.from_euler('ZYX', self.imu_rotation_rpy[::-1]).as_matrix()

    def imu_to_body(self, frame: str, vectors: np.ndarray, what: str) -> np.ndarray:
        """(N, 3) IMU vectors of one frame in the body axes FRD."""
        if frame == records.FRAME_FRD:
            return vectors
        if frame == records.FRAME_FLU:
            return vectors * np.array([1.0, -1.0, -1.0])
        if self.imu_frame is not None and frame == self.imu_frame:
            return vectors @ self.imu_rotation.T
        known = ', '.join(BODY_FRAMES + ((self.imu_frame,) if self.imu_frame else ()))
        raise AerostateError(f'{what}: IMU frame_id {frame!r} is not described ({self.source}: '
                             f'imu_frame_id; known: {known})')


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
    t: np.ndarray
    inputs: dict               # input name → (N,) array (the fields of Inputs)
    measured: np.ndarray       # (N, 3): MEASURED_COEFFICIENTS
    dynamic_pressure: np.ndarray   # (N,) q̄ at the CG, Pa
    rates_hz: dict = field(default_factory=dict)     # topic → measured rate
    fit_rate_hz: float = math.nan
    notes: list = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def _same_topic(a: str, b: str) -> bool:
    return a.lstrip('/') == b.lstrip('/')


# The message type of each input the fit reads.
_MESSAGE_TYPES = {
    'imu': 'sensor_msgs/msg/Imu',
    'air_data': 'geometry_msgs/msg/TwistWithCovarianceStamped',
    'controls': 'sensor_msgs/msg/JointState',
    'dynamic_pressure': 'sensor_msgs/msg/FluidPressure',
    'static_pressure': 'sensor_msgs/msg/FluidPressure',
    'temperature': 'sensor_msgs/msg/Temperature',
}


def _bag_topic(have: dict, wanted: str):
    """Return the bag's spelling of topic ``wanted`` (relative and absolute names are the same)."""
    for topic in have:
        if _same_topic(topic, wanted):
            return topic
    return None


def _stamp(msg) -> float:
    return records.stamp_to_seconds(msg.header.stamp)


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


def _read_topics(reader: BagReader, instruments: Instruments, source: str) -> dict:
    have = reader.topics()
    names = {}
    for name in ('imu', 'air_data', 'controls', 'dynamic_pressure', 'static_pressure',
                 'temperature'):
        topic = _bag_topic(have, instruments.topics[name])
        if topic is not None:
            if have[topic] != _MESSAGE_TYPES[name]:     # else its fields are not there
                raise AerostateError(f'{source}: topic {topic} has type {have[topic]}, '
                                     f'expected {_MESSAGE_TYPES[name]}')
            names[topic] = name
        elif name in ('imu', 'air_data', 'controls'):
            raise AerostateError(f'{source}: no topic {instruments.topics[name]} ({name}); '
                                 f"the bag has {', '.join(sorted(have)) or 'no topics'}")
    data = {name: [] for name in names.values()}
    for topic, _, msg in reader.messages(list(names)):
        data[names[topic]].append(msg)
    for name in ('imu', 'air_data', 'controls'):
        if len(data[name]) < MIN_MESSAGES:
            raise AerostateError(f'{source}: topic {instruments.topics[name]} has '
                                 f'{len(data[name])} messages, too few to fit')
    for topic, name in names.items():
        steps = np.diff([_stamp(m) for m in data[name]])
        if not np.all(steps > 0.0):     # rates, filters and interpolation need increasing t
            raise AerostateError(
                f'{source}: topic {topic}: {int(np.count_nonzero(steps <= 0.0))} of '
                f'{len(data[name])} messages repeat or precede an earlier stamp; the fit needs '
                'stamps that increase on each topic')
    return data


def _imu_arrays(messages, instruments: Instruments, source: str):
    t = np.array([_stamp(m) for m in messages])
    gyro = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                     for m in messages])
    accel = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in messages])
    frames = np.array([m.header.frame_id for m in messages])
    for frame in np.unique(frames):
        rows = frames == frame
        gyro[rows] = instruments.imu_to_body(str(frame), gyro[rows], source)
        accel[rows] = instruments.imu_to_body(str(frame), accel[rows], source)
    return t, gyro, accel


def _air_arrays(messages, source: str):
    t, velocity = [], []
    for m in messages:
        lin = m.twist.twist.linear
        try:
            velocity.append(records.to_frd([lin.x, lin.y, lin.z], m.header.frame_id))
        except records.InvalidInput as exc:
            raise AerostateError(f'{source}: air data: {exc}') from None
        t.append(_stamp(m))
    return np.array(t), np.array(velocity)


def _controls(messages, joints: dict, source: str) -> tuple:
    t, values = [], []
    for m in messages:
        positions = dict(zip(m.name, m.position))
        missing = [joints[n] for n in records.CONTROL_NAMES if joints[n] not in positions]
        if missing:
            raise AerostateError(f"{source}: control_surfaces: no joint {', '.join(missing)} "
                                 f"(the message names {', '.join(m.name)})")
        t.append(_stamp(m))
        values.append([positions[joints[n]] for n in records.CONTROL_NAMES])
    return np.array(t), np.array(values)


def _take_out_lever_arm(t, accel, gyro, position, window_s):
    """Specific force at the CG from the accelerometer at ``position``: f − ω̇×r − ω×(ω×r)."""
    if not np.any(position):
        return accel
    r = np.broadcast_to(np.asarray(position, dtype=float), accel.shape)
    rates = smooth(t, gyro, window_s)
    rates_dot = smooth(t, gyro, window_s, deriv=1)
    return accel - np.cross(rates_dot, r) - np.cross(rates, np.cross(rates, r))


def _dynamic_pressure(data, t_air, velocity, instruments, notes):
    """q̄ at the air-data head at ``t_air``: its topic, else ½ρV² (module docstring)."""
    if data.get('dynamic_pressure'):
        t_q = np.array([_stamp(m) for m in data['dynamic_pressure']])
        return np.interp(t_air, t_q, [m.fluid_pressure for m in data['dynamic_pressure']])
    speed2 = np.sum(velocity ** 2, axis=1)
    if data.get('static_pressure') and data.get('temperature'):
        t_p = np.array([_stamp(m) for m in data['static_pressure']])
        t_T = np.array([_stamp(m) for m in data['temperature']])
        pressure = np.interp(t_air, t_p, [m.fluid_pressure for m in data['static_pressure']])
        kelvin = np.interp(t_air, t_T, [m.temperature + 273.15 for m in data['temperature']])
        notes.append('dynamic pressure: 1/2 rho V^2, rho from the static pressure and '
                     'temperature topics')
        return 0.5 * pressure / (SPECIFIC_GAS_CONSTANT * kelvin) * speed2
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
        data = _read_topics(reader, instruments, source)
    notes = [f'{source}: {line}' for line in metadata_conflicts(metadata, instruments)]
    t_imu, gyro, accel = _imu_arrays(data['imu'], instruments, source)
    t_air, velocity = _air_arrays(data['air_data'], source)
    t_c, surfaces = _controls(data['controls'], instruments.joints, source)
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
    qbar = _dynamic_pressure(data, t_air, velocity, instruments, local)
    reduced = measured_coefficients(t_imu, gyro, accel, t_air, velocity, qbar, model.geometry,
                                    model.mass, instruments.boom_position, window_s=window)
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
