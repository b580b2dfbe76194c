"""
Sensor and truth records of the topic contract, and their ROS messages.

The core (estimator, synthesis, identification) works on these plain
records, in SI units, radians and the body frame FRD (PX4/MAVROS
``base_link_frd``). This module is the one place where they are converted
from and to the ROS messages of the topic contract (README, "Topic
contract"); it uses message classes and no DDS.

Frames: ``base_link`` is FLU (REP-103), ``base_link_frd`` FRD. A vector
converts between them by negating y and z. A sensor's own frame (an IMU in
``imu_link``, REP-145) is accepted when a :class:`Mounting` describes it:
its rotation to ``base_link_frd``. Where the sensor sits (its lever arm)
is the estimator's business, not the conversion's: the conversion only
turns axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math
import struct

from aerostate_ros.errors import InvalidInput
import numpy as np

FRAME_FRD = 'base_link_frd'
FRAME_FLU = 'base_link'
FRAMES = (FRAME_FRD, FRAME_FLU)
CONTROL_NAMES = ('elevator', 'aileron', 'rudder')

TOPIC_AIR_DATA = 'air_data'
TOPIC_DYNAMIC_PRESSURE = 'air_data/dynamic_pressure'
TOPIC_IMU = 'imu'
TOPIC_CONTROLS = 'control_surfaces'
TOPIC_THRUST = 'thrust'
TOPIC_STATIC_PRESSURE = 'air_data/static_pressure'
TOPIC_TEMPERATURE = 'air_data/temperature'
TOPIC_TRUTH_AIR_DATA = 'truth/air_data'
TOPIC_TRUTH_FLOW_STATE = 'truth/flow_state'
TOPIC_TRUTH_COEFFICIENTS = 'truth/coefficients'

TOPIC_TYPES = {
    TOPIC_AIR_DATA: 'geometry_msgs/msg/TwistWithCovarianceStamped',
    TOPIC_DYNAMIC_PRESSURE: 'sensor_msgs/msg/FluidPressure',
    TOPIC_IMU: 'sensor_msgs/msg/Imu',
    TOPIC_CONTROLS: 'sensor_msgs/msg/JointState',
    TOPIC_THRUST: 'geometry_msgs/msg/WrenchStamped',
    TOPIC_STATIC_PRESSURE: 'sensor_msgs/msg/FluidPressure',
    TOPIC_TEMPERATURE: 'sensor_msgs/msg/Temperature',
    TOPIC_TRUTH_AIR_DATA: 'geometry_msgs/msg/TwistWithCovarianceStamped',
    TOPIC_TRUTH_FLOW_STATE: 'sensor_msgs/msg/JointState',
    TOPIC_TRUTH_COEFFICIENTS: 'geometry_msgs/msg/WrenchStamped',
}

# Wind-tunnel bags only, not part of the flight/node contract: the balance's
# measured coefficients (same message and meaning as truth/coefficients).
TOPIC_TUNNEL_BALANCE = 'tunnel/balance'
TUNNEL_TOPIC_TYPES = {TOPIC_TUNNEL_BALANCE: 'geometry_msgs/msg/WrenchStamped'}

_FLU_FROM_FRD = np.array([1.0, -1.0, -1.0])
SPECIFIC_GAS_CONSTANT = 287.05287       # J/(kg·K), dry air (ISA)
CELSIUS_ZERO_K = 273.15


@dataclass
class AirData:
    """Air-relative velocity in FRD, m/s, with its 3x3 covariance, m²/s²."""

    t: float
    velocity: np.ndarray
    covariance: np.ndarray

    @property
    def airspeed(self) -> float:
        return float(np.linalg.norm(self.velocity))

    @property
    def alpha(self) -> float:
        """α = atan2(w, u)."""
        return math.atan2(self.velocity[2], self.velocity[0])

    @property
    def beta(self) -> float:
        """β = asin(v / V)."""
        V = self.airspeed
        return math.asin(max(-1.0, min(1.0, self.velocity[1] / V))) if V > 0.0 else 0.0

    @staticmethod
    def from_angles(t, airspeed, alpha, beta, covariance=None) -> 'AirData':
        velocity = airspeed * np.array([math.cos(alpha) * math.cos(beta), math.sin(beta),
                                        math.sin(alpha) * math.cos(beta)])
        cov = np.zeros((3, 3)) if covariance is None else np.asarray(covariance, float)
        return AirData(t, velocity, cov)


@dataclass
class DynamicPressure:
    t: float
    pascal: float
    variance: float = 0.0


@dataclass
class StaticPressure:
    """Static (ambient) pressure of the air-data computer, Pa, and its variance, Pa²."""

    t: float
    pascal: float
    variance: float = 0.0


@dataclass
class AirTemperature:
    """Outside (static) air temperature, K, and its variance, K²."""

    t: float
    kelvin: float
    variance: float = 0.0


def air_density(pascal: float, kelvin: float) -> float:
    """ρ = p/(R·T) of dry air (ideal gas), kg/m³."""
    return pascal / (SPECIFIC_GAS_CONSTANT * kelvin)


@dataclass
class ImuSample:
    """Body rates (rad/s) and specific force (m/s², gravity not removed, REP-145), FRD."""

    t: float
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray


@dataclass
class Controls:
    """Control-surface positions, rad."""

    t: float
    elevator: float
    aileron: float
    rudder: float


@dataclass
class Thrust:
    """Propulsion force (N) and moment (N·m) at the CG, body FRD."""

    t: float
    force: np.ndarray
    moment: np.ndarray


@dataclass
class FlowStateTruth:
    t: float
    names: tuple
    values: np.ndarray
    rates: np.ndarray


@dataclass
class Coefficients:
    """(C_X, C_Y, C_Z, C_l, C_m, C_n), body FRD, nondimensional."""

    t: float
    values: np.ndarray


# --- ROS message conversion -------------------------------------------------

# builtin_interfaces/Time: int32 sec, uint32 nanosec < 10^9.
STAMP_SEC_MIN, STAMP_SEC_MAX = -2 ** 31, 2 ** 31 - 1
_NS_PER_S = 1_000_000_000


def resolve_name(name: str, namespace: str = '/') -> str:
    """Make a topic name absolute as ROS resolves it: ``imu`` in ``/`` is ``/imu``."""
    name = name.strip()
    if name.startswith('/'):
        return '/' + name.strip('/')
    return namespace.rstrip('/') + '/' + name.strip('/')


def stamp_to_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def input_stamp_seconds(sec: int, nanosec: int) -> float:
    """
    Return an input's header stamp in seconds.

    Raises InvalidInput (``invalid_stamp``) for a nanosec of 10^9 or more,
    which builtin_interfaces/Time does not allow.
    """
    if nanosec >= _NS_PER_S:
        raise InvalidInput('invalid_stamp', f'header stamp nanosec {nanosec} not below 10^9')
    return sec + nanosec * 1e-9


def stamp_parts(t: float) -> tuple:
    """
    Return (sec, nanosec) of the builtin_interfaces/Time nearest ``t`` seconds.

    Saturated at the ends of the type (sec int32): a float near 2^31 s
    cannot tell 2147483647.999999999 from 2147483648, and the stamp must
    stay a valid Time either way.
    """
    if t != t:
        raise ValueError('a NaN time has no stamp')
    if t >= STAMP_SEC_MAX + 1.0:
        return STAMP_SEC_MAX, _NS_PER_S - 1
    if t < STAMP_SEC_MIN:
        return STAMP_SEC_MIN, 0
    return stamp_parts_ns(int(round(t * 1e9)))


def stamp_parts_ns(time_ns: int) -> tuple:
    """Return :func:`stamp_parts` of an integer time in nanoseconds."""
    sec, nanosec = divmod(time_ns, _NS_PER_S)
    if sec > STAMP_SEC_MAX:
        return STAMP_SEC_MAX, _NS_PER_S - 1
    if sec < STAMP_SEC_MIN:
        return STAMP_SEC_MIN, 0
    return sec, nanosec


def seconds_to_stamp(t: float):
    from builtin_interfaces.msg import Time
    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


def _input_stamp(stamp) -> float:
    return input_stamp_seconds(stamp.sec, stamp.nanosec)


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """
    Return R = Rz(yaw)·Ry(pitch)·Rx(roll), angles in radians.

    The z-y-x (yaw, pitch, roll) rotation of a frame's axes in its parent
    (URDF ``rpy``, tf2's ``setRPY``); v_parent = R·v_frame.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


class Mounting:
    """
    The frames each input's messages may come in, and the control-surface joint names.

    ``frames[input]`` maps a frame_id to the rotation from its axes to
    ``base_link_frd`` (None: already FRD). ``base_link`` and ``base_link_frd``
    are accepted on every input; ``sensor_frames`` adds, per input name, a
    (frame_id, 3x3 rotation) pair. ``joints`` names the elevator, aileron and
    rudder in the control-surface JointState.
    """

    def __init__(self, sensor_frames=None, joints=CONTROL_NAMES):
        self.frames = {}
        for name in ('air_data', 'imu'):
            frames = {FRAME_FRD: None, FRAME_FLU: _FLU}
            extra = (sensor_frames or {}).get(name)
            if extra is not None and extra[0] not in frames:
                frames[extra[0]] = np.asarray(extra[1], dtype=float)
            self.frames[name] = frames
        self.joints = tuple(joints)

    @classmethod
    def from_settings(cls, settings) -> 'Mounting':
        """
        Return the mounting the estimator settings describe.

        From their ``*_frame_id``, ``*_rotation_rpy_deg`` and ``*_joint``.
        """
        frames = {name: (getattr(settings, f'{name}_frame_id'), rotation_from_rpy(
            *(math.radians(a) for a in getattr(settings, f'{name}_rotation_rpy_deg'))))
            for name in ('air_data', 'imu')}
        return cls(frames, (settings.elevator_joint, settings.aileron_joint,
                            settings.rudder_joint))


_FLU = np.diag(_FLU_FROM_FRD)
DEFAULT_MOUNTING = Mounting()


def _rotation(frames: dict, frame_id: str, what: str):
    try:
        return frames[frame_id]
    except KeyError:
        expected = ' or '.join(map(repr, frames))
        raise InvalidInput('unknown_frame',
                           f'{what}: frame_id {frame_id!r}: expected {expected}') from None


def _turn(vector, rotation) -> np.ndarray:
    v = np.asarray(vector, dtype=float)
    if rotation is None:
        return v
    if rotation is _FLU:
        return v * _FLU_FROM_FRD
    return rotation @ v


def _turn_covariance(cov3, rotation):
    if rotation is None:
        return cov3
    return rotation @ cov3 @ rotation.T


def to_frd(vector, frame_id: str) -> np.ndarray:
    """``vector`` in ``base_link`` or ``base_link_frd`` axes, in FRD."""
    return _turn(vector, _rotation(DEFAULT_MOUNTING.frames['imu'], frame_id, 'vector'))


def _check_covariance(cov, what: str, absent_marker: bool = False) -> None:
    """
    Check a message's 3x3 covariance block: finite, no negative variance.

    All zeros means unknown, as sensor_msgs documents. ``absent_marker``: sensor_msgs/Imu's
    covariance[0] = -1, "no estimate of this field", which for the rates or specific force means no
    data.
    """
    if absent_marker and cov[0] == -1.0:
        raise InvalidInput('no_data', f'{what}: covariance[0] = -1 (the sensor marks it absent)')
    if not (all(map(math.isfinite, cov)) and cov[0] >= 0.0 and cov[4] >= 0.0 and cov[8] >= 0.0):
        raise InvalidInput('bad_covariance',
                           f'{what}: covariance has a negative or non-finite value')


def _header(msg_header, t, frame_id):
    msg_header.stamp.sec, msg_header.stamp.nanosec = stamp_parts(t)
    msg_header.frame_id = frame_id


def air_data_to_msg(record: AirData, frame_id: str = FRAME_FRD):
    from geometry_msgs.msg import TwistWithCovarianceStamped
    msg = TwistWithCovarianceStamped()
    _header(msg.header, record.t, frame_id)
    turn = _rotation(DEFAULT_MOUNTING.frames['air_data'], frame_id, 'air_data')
    v = _turn(record.velocity, turn)   # FRD↔FLU is its own inverse
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = map(float, v)
    cov = np.zeros((6, 6))
    cov[:3, :3] = _turn_covariance(np.asarray(record.covariance, float), turn)
    msg.twist.covariance = [float(c) for c in cov.ravel()]
    return msg


def air_data_from_msg(msg, mounting=None) -> AirData:
    lin = msg.twist.twist.linear
    return _air_data(_input_stamp(msg.header.stamp), msg.header.frame_id,
                     [lin.x, lin.y, lin.z], msg.twist.covariance, mounting)


_LINEAR_BLOCK = (0, 1, 2, 6, 7, 8, 12, 13, 14)   # rows and columns 0-2 of a row-major 6x6


def _air_data(t, frame, linear, covariance6x6, mounting=None) -> AirData:
    turn = _rotation((mounting or DEFAULT_MOUNTING).frames['air_data'], frame, 'air_data')
    block = [covariance6x6[i] for i in _LINEAR_BLOCK]
    _check_covariance(block, 'air_data linear velocity')
    return AirData(t, _turn(linear, turn),
                   _turn_covariance(np.array(block, dtype=float).reshape(3, 3), turn))


def dynamic_pressure_to_msg(record: DynamicPressure, frame_id: str = FRAME_FRD):
    from sensor_msgs.msg import FluidPressure
    msg = FluidPressure()
    _header(msg.header, record.t, frame_id)
    msg.fluid_pressure = float(record.pascal)
    msg.variance = float(record.variance)
    return msg


def dynamic_pressure_from_msg(msg, mounting=None) -> DynamicPressure:
    return _dynamic_pressure(_input_stamp(msg.header.stamp), msg.fluid_pressure,
                             msg.variance)


def _dynamic_pressure(t, pascal, variance) -> DynamicPressure:
    if not variance >= 0.0:          # 0: unknown (sensor_msgs/FluidPressure); NaN fails too
        raise InvalidInput('bad_covariance', f'dynamic pressure variance {variance!r}')
    return DynamicPressure(t, float(pascal), float(variance))


def static_pressure_to_msg(record: StaticPressure, frame_id: str = FRAME_FRD):
    from sensor_msgs.msg import FluidPressure
    msg = FluidPressure()
    _header(msg.header, record.t, frame_id)
    msg.fluid_pressure = float(record.pascal)
    msg.variance = float(record.variance)
    return msg


def static_pressure_from_msg(msg, mounting=None) -> StaticPressure:
    return _static_pressure(_input_stamp(msg.header.stamp), msg.fluid_pressure, msg.variance)


def _static_pressure(t, pascal, variance) -> StaticPressure:
    if not variance >= 0.0:          # 0: unknown (sensor_msgs/FluidPressure); NaN fails too
        raise InvalidInput('bad_covariance', f'static pressure variance {variance!r}')
    return StaticPressure(t, float(pascal), float(variance))


def temperature_to_msg(record: AirTemperature, frame_id: str = FRAME_FRD):
    """Return the sensor_msgs/Temperature (°C) of a record (K)."""
    from sensor_msgs.msg import Temperature
    msg = Temperature()
    _header(msg.header, record.t, frame_id)
    msg.temperature = float(record.kelvin - CELSIUS_ZERO_K)
    msg.variance = float(record.variance)
    return msg


def temperature_from_msg(msg, mounting=None) -> AirTemperature:
    """Return the record (K) of a sensor_msgs/Temperature (°C)."""
    return _temperature(_input_stamp(msg.header.stamp), msg.temperature, msg.variance)


def _temperature(t, celsius, variance) -> AirTemperature:
    if not variance >= 0.0:          # 0: unknown (sensor_msgs/Temperature); NaN fails too
        raise InvalidInput('bad_covariance', f'temperature variance {variance!r}')
    return AirTemperature(t, float(celsius) + CELSIUS_ZERO_K, float(variance))


def imu_to_msg(record: ImuSample, frame_id: str = FRAME_FRD, gyro_variance=0.0,
               accel_variance=0.0):
    from sensor_msgs.msg import Imu
    msg = Imu()
    _header(msg.header, record.t, frame_id)
    turn = _rotation(DEFAULT_MOUNTING.frames['imu'], frame_id, 'imu')
    w = _turn(record.angular_velocity, turn)
    a = _turn(record.linear_acceleration, turn)
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, w)
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = map(float, a)
    msg.orientation_covariance[0] = -1.0            # no orientation estimate (sensor_msgs/Imu)
    msg.angular_velocity_covariance = [float(v) for v in (np.eye(3) * gyro_variance).ravel()]
    msg.linear_acceleration_covariance = [float(v) for v in (np.eye(3) * accel_variance).ravel()]
    return msg


def imu_from_msg(msg, mounting=None) -> ImuSample:
    """
    Rates and specific force.

    The orientation (and its covariance) is not used, so a zero or non-finite quaternion
    does not matter.
    """
    w, a = msg.angular_velocity, msg.linear_acceleration
    return _imu(_input_stamp(msg.header.stamp), msg.header.frame_id,
                [w.x, w.y, w.z], msg.angular_velocity_covariance,
                [a.x, a.y, a.z], msg.linear_acceleration_covariance, mounting)


def _imu(t, frame, angular_velocity, angular_velocity_covariance, linear_acceleration,
         linear_acceleration_covariance, mounting=None) -> ImuSample:
    turn = _rotation((mounting or DEFAULT_MOUNTING).frames['imu'], frame, 'imu')
    _check_covariance(angular_velocity_covariance, 'imu angular_velocity', True)
    _check_covariance(linear_acceleration_covariance, 'imu linear_acceleration', True)
    return ImuSample(t, _turn(angular_velocity, turn), _turn(linear_acceleration, turn))


def controls_to_msg(record: Controls):
    from sensor_msgs.msg import JointState
    msg = JointState()
    _header(msg.header, record.t, '')
    msg.name = list(CONTROL_NAMES)
    msg.position = [float(record.elevator), float(record.aileron), float(record.rudder)]
    return msg


def controls_from_msg(msg, mounting=None) -> Controls:
    return _controls(_input_stamp(msg.header.stamp), list(msg.name), msg.position, mounting)


def _controls(t, names, positions, mounting=None) -> Controls:
    """
    Return the elevator, aileron and rudder of a JointState by the mounting's joint names.

    Other joints (trim tabs, flaps) are ignored.
    """
    if len(positions) != len(names):
        raise InvalidInput('wrong_length',
                           f'control_surfaces: {len(names)} names but {len(positions)} '
                           f'positions')
    joints = (mounting or DEFAULT_MOUNTING).joints
    pos = dict(zip(names, positions))
    try:
        return Controls(t, float(pos[joints[0]]), float(pos[joints[1]]), float(pos[joints[2]]))
    except KeyError:
        missing = [n for n in joints if n not in pos]
        raise InvalidInput('missing_name',
                           f"control_surfaces: missing {', '.join(missing)}") from None


def thrust_to_msg(record: Thrust, frame_id: str = FRAME_FRD):
    from geometry_msgs.msg import WrenchStamped
    msg = WrenchStamped()
    _header(msg.header, record.t, frame_id)
    turn = _rotation(DEFAULT_MOUNTING.frames['imu'], frame_id, 'thrust')
    f, m = _turn(record.force, turn), _turn(record.moment, turn)
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = map(float, f)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = map(float, m)
    return msg


def thrust_from_msg(msg, mounting=None) -> Thrust:
    """
    Return the thrust of a WrenchStamped in ``base_link_frd`` or ``base_link``.

    Force and moment at the CG.
    """
    f, m = msg.wrench.force, msg.wrench.torque
    return _thrust(_input_stamp(msg.header.stamp), msg.header.frame_id,
                   (f.x, f.y, f.z), (m.x, m.y, m.z))


def _thrust(t, frame, force, moment) -> Thrust:
    turn = _rotation(DEFAULT_MOUNTING.frames['imu'], frame, 'thrust')
    return Thrust(t, _turn(force, turn), _turn(moment, turn))


def flow_state_to_msg(record: FlowStateTruth, stddev=None, msg=None):
    """
    JointState: name per flow state, position = value, velocity = rate, effort = 1σ.

    ``msg``: a JointState to fill in place and return (a publisher that sends
    one per estimate reuses it); a new one if None.
    """
    if msg is None:
        from sensor_msgs.msg import JointState
        msg = JointState()
    _header(msg.header, record.t, '')
    msg.name = list(record.names)
    msg.position = [float(v) for v in record.values]
    msg.velocity = [float(v) for v in record.rates]
    msg.effort = [] if stddev is None else [float(v) for v in stddev]
    return msg


def flow_state_from_msg(msg) -> FlowStateTruth:
    return FlowStateTruth(stamp_to_seconds(msg.header.stamp), tuple(msg.name),
                          np.asarray(msg.position, float), np.asarray(msg.velocity, float))


def coefficients_to_msg(record: Coefficients, msg=None):
    """
    Fill a WrenchStamped in base_link_frd: force = (C_X, C_Y, C_Z), torque = (C_l, C_m, C_n).

    ``msg``: a WrenchStamped to fill in place and return; a new one if None.
    """
    if msg is None:
        from geometry_msgs.msg import WrenchStamped
        msg = WrenchStamped()
    _header(msg.header, record.t, FRAME_FRD)
    c = [float(v) for v in record.values]
    force, torque = msg.wrench.force, msg.wrench.torque
    force.x, force.y, force.z = c[0], c[1], c[2]
    torque.x, torque.y, torque.z = c[3], c[4], c[5]
    return msg


def coefficients_from_msg(msg) -> Coefficients:
    f, m = msg.wrench.force, msg.wrench.torque
    return Coefficients(stamp_to_seconds(msg.header.stamp),
                        np.array([f.x, f.y, f.z, m.x, m.y, m.z], dtype=float))


# --- CDR: the serialized messages, for raw subscriptions and pre-serialized publishing ------
#
# The node takes its inputs as CDR bytes (``raw=True`` subscriptions) and publishes its
# estimates as CDR bytes: in rclpy, deserializing a sensor_msgs/Imu into a Python message
# object costs several times what the values are worth to the estimator, and so does
# serializing a filled WrenchStamped. The functions below read and write the plain CDR
# (XCDR1) rmw_fastrtps exchanges: a 4-byte encapsulation header (byte 1: 1 little, 0 big
# endian), then each primitive aligned to its size (8 at most) counted from the end of that
# header; strings and sequences a uint32 length first (a string's includes its NUL).
# They give the records of the ``*_from_msg`` functions (same checks, same floats) and the
# bytes ``serialize_message`` gives, padding zeroed (tested against rclpy's own).

class NotCdr(ValueError):
    """Bytes that are not plain CDR of the expected type (decode them with rclpy instead)."""


_CDR_LITTLE_ENDIAN = b'\x00\x01\x00\x00'
_CDR_HEADER = 4
_STAMP = struct.Struct('<iI')


def _cdr_header(data: bytes) -> tuple:
    """(byte order for struct, stamp in s, frame_id, position after the Header)."""
    if len(data) < 16 or data[0] != 0 or data[1] > 1:
        raise NotCdr('not plain CDR')
    order = '<' if data[1] else '>'
    sec, nanosec, length = struct.unpack_from(order + 'iII', data, _CDR_HEADER)
    end = 16 + length
    if length == 0 or end > len(data):
        raise NotCdr('frame_id runs past the data')
    return order, input_stamp_seconds(sec, nanosec), _text(data[16:end - 1]), end


def _text(data: bytes) -> str:
    try:
        return data.decode()
    except UnicodeDecodeError:
        raise InvalidInput('undecodable', 'a string that is not valid UTF-8') from None


def _align(pos: int, size: int) -> int:
    return pos + (-(pos - _CDR_HEADER) % size)


def _doubles(data: bytes, order: str, pos: int, count: int) -> tuple:
    try:
        return struct.unpack_from(f'{order}{count}d', data, _align(pos, 8))
    except struct.error as exc:
        raise NotCdr(str(exc)) from None


def air_data_from_cdr(data: bytes, mounting=None) -> AirData:
    """:func:`air_data_from_msg` of a TwistWithCovarianceStamped's CDR."""
    order, t, frame, pos = _cdr_header(data)
    values = _doubles(data, order, pos, 42)        # twist (linear, angular), covariance 6x6
    return _air_data(t, frame, values[0:3], values[6:42], mounting)


def dynamic_pressure_from_cdr(data: bytes, mounting=None) -> DynamicPressure:
    """:func:`dynamic_pressure_from_msg` of a FluidPressure's CDR."""
    order, t, _, pos = _cdr_header(data)
    pascal, variance = _doubles(data, order, pos, 2)
    return _dynamic_pressure(t, pascal, variance)


def static_pressure_from_cdr(data: bytes, mounting=None) -> StaticPressure:
    """:func:`static_pressure_from_msg` of a FluidPressure's CDR."""
    order, t, _, pos = _cdr_header(data)
    pascal, variance = _doubles(data, order, pos, 2)
    return _static_pressure(t, pascal, variance)


def temperature_from_cdr(data: bytes, mounting=None) -> AirTemperature:
    """:func:`temperature_from_msg` of a Temperature's CDR."""
    order, t, _, pos = _cdr_header(data)
    celsius, variance = _doubles(data, order, pos, 2)
    return _temperature(t, celsius, variance)


def imu_from_cdr(data: bytes, mounting=None) -> ImuSample:
    """:func:`imu_from_msg` of an Imu's CDR."""
    order, t, frame, pos = _cdr_header(data)
    # orientation 4, its covariance 9, angular_velocity 3, covariance 9, linear_acceleration
    # 3, covariance 9
    v = _doubles(data, order, pos, 37)
    return _imu(t, frame, v[13:16], v[16:25], v[25:28], v[28:37], mounting)


def _sequence_count(data: bytes, order: str, pos: int) -> tuple:
    pos = _align(pos, 4)
    if pos + 4 > len(data):
        raise NotCdr('sequence length runs past the data')
    return struct.unpack_from(order + 'I', data, pos)[0], pos + 4


def _joint_state_from_cdr(data: bytes, sequences: int) -> tuple:
    """
    Read a JointState's CDR.

    Return (stamp, names, and the first ``sequences`` of position, velocity, effort).
    """
    order, t, _, pos = _cdr_header(data)
    count, pos = _sequence_count(data, order, pos)
    names = []
    for _ in range(count):
        length, pos = _sequence_count(data, order, pos)
        if length == 0 or pos + length > len(data):
            raise NotCdr('name runs past the data')
        names.append(_text(data[pos:pos + length - 1]))
        pos += length
    values = []
    for _ in range(sequences):
        count, pos = _sequence_count(data, order, pos)
        values.append(_doubles(data, order, pos, count) if count else ())
        pos = _align(pos, 8) + 8 * count if count else pos
    return t, names, values


def controls_from_cdr(data: bytes, mounting=None) -> Controls:
    """:func:`controls_from_msg` of a JointState's CDR (names and positions)."""
    t, names, (positions,) = _joint_state_from_cdr(data, 1)
    return _controls(t, names, positions, mounting)


def flow_state_from_cdr(data: bytes) -> FlowStateTruth:
    """:func:`flow_state_from_msg` of a JointState's CDR."""
    t, names, (values, rates) = _joint_state_from_cdr(data, 2)
    return FlowStateTruth(t, tuple(names), np.asarray(values, float), np.asarray(rates, float))


def coefficients_from_cdr(data: bytes) -> Coefficients:
    """:func:`coefficients_from_msg` of a WrenchStamped's CDR."""
    order, t, _, pos = _cdr_header(data)
    return Coefficients(t, np.array(_doubles(data, order, pos, 6), dtype=float))


def thrust_from_cdr(data: bytes, mounting=None) -> Thrust:
    """:func:`thrust_from_msg` of a WrenchStamped's CDR."""
    order, t, frame, pos = _cdr_header(data)
    v = _doubles(data, order, pos, 6)
    return _thrust(t, frame, v[0:3], v[3:6])


def _cdr_string(s: str, pos: int) -> tuple:
    """(bytes, position after) of a string written at ``pos``: padding to 4, length, text, NUL."""
    text = s.encode() + b'\0'
    pad = -(pos - _CDR_HEADER) % 4
    return bytes(pad) + struct.pack('<I', len(text)) + text, pos + pad + 4 + len(text)


def _double_sequences(pos: int, counts) -> str:
    """Return the struct format (after '<') of double sequences of ``counts`` at ``pos``."""
    fmt = ''
    for count in counts:
        pad = -(pos - _CDR_HEADER) % 4
        fmt += 'x' * pad + 'I'
        pos += pad + 4
        if count:
            pad = -(pos - _CDR_HEADER) % 8
            fmt += 'x' * pad + f'{count}d'
            pos += pad + 8 * count
    return fmt


def _stamp_bytes(t: float) -> bytes:
    return _STAMP.pack(*stamp_parts(t))


def _floats(values) -> list:
    return np.asarray(values, dtype=float).tolist()   # struct packs Python floats fastest


def clock_to_cdr(time_ns: int) -> bytes:
    """Return the CDR of a ``rosgraph_msgs/msg/Clock`` at ``time_ns`` (int32 sec, uint32 ns)."""
    return _CDR_LITTLE_ENDIAN + _STAMP.pack(*stamp_parts_ns(time_ns))


@lru_cache(maxsize=None)
def _wrench_layout(frame_id: str) -> tuple:
    """(bytes from frame_id to the force, struct of the six values)."""
    frame, pos = _cdr_string(frame_id, _CDR_HEADER + 8)
    pad = -(pos - _CDR_HEADER) % 8
    return frame + bytes(pad), struct.Struct('<6d')


def coefficients_to_cdr(record: Coefficients) -> bytes:
    """Return the CDR of :func:`coefficients_to_msg` ``(record)``."""
    middle, values = _wrench_layout(FRAME_FRD)
    return (_CDR_LITTLE_ENDIAN + _stamp_bytes(record.t) + middle
            + values.pack(*_floats(record.values)))


@lru_cache(maxsize=None)
def _joint_state_layout(names: tuple, counts: tuple) -> tuple:
    """(bytes from frame_id to the end of the names, struct of position, velocity, effort)."""
    middle, pos = _cdr_string('', _CDR_HEADER + 8)
    count = struct.pack('<I', len(names))
    pad = -(pos - _CDR_HEADER) % 4
    middle += bytes(pad) + count
    pos += pad + 4
    for name in names:
        text, pos = _cdr_string(name, pos)
        middle += text
    return middle, struct.Struct('<' + _double_sequences(pos, counts))


def flow_state_to_cdr(record: FlowStateTruth, stddev=None) -> bytes:
    """Return the CDR of :func:`flow_state_to_msg` ``(record, stddev)``."""
    effort = [] if stddev is None else _floats(stddev)
    values, rates = _floats(record.values), _floats(record.rates)
    middle, sequences = _joint_state_layout(tuple(record.names),
                                            (len(values), len(rates), len(effort)))
    return (_CDR_LITTLE_ENDIAN + _stamp_bytes(record.t) + middle
            + sequences.pack(len(values), *values, len(rates), *rates, len(effort), *effort))
