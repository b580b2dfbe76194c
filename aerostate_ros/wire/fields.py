"""
Records from the fields of a decoded message: the stamps, frames and checks both codecs share.

:mod:`aerostate_ros.wire.cdr` reads the fields out of CDR bytes,
:mod:`aerostate_ros.wire.messages` out of rclpy message objects; both
hand them to the ``*_record`` builders here, so an input becomes the same
record (same checks, same floats, same :class:`~aerostate_ros.errors.InvalidInput`)
whichever way it arrives.

Frames: ``base_link`` is FLU (REP-103), ``base_link_frd`` FRD. A vector
converts between them by negating y and z. A sensor's own frame (an IMU in
``imu_link``, REP-145) is accepted when a :class:`Mounting` describes it:
its rotation to ``base_link_frd``. Where the sensor sits (its lever arm)
is the estimator's business, not the conversion's: the conversion only
turns axes.
"""

from __future__ import annotations

import math

from aerostate_ros.errors import InvalidInput
from aerostate_ros.records import (
    AirData,
    AirTemperature,
    CELSIUS_ZERO_K,
    CONTROL_NAMES,
    Controls,
    DynamicPressure,
    FRAME_FLU,
    FRAME_FRD,
    ImuSample,
    StaticPressure,
    Thrust,
)
import numpy as np

# builtin_interfaces/Time: int32 sec, uint32 nanosec < 10^9.
STAMP_SEC_MIN, STAMP_SEC_MAX = -2 ** 31, 2 ** 31 - 1
NS_PER_S = 1_000_000_000

_FLU_FROM_FRD = np.array([1.0, -1.0, -1.0])
FLU = np.diag(_FLU_FROM_FRD)      # the rotation between base_link and base_link_frd


# -- stamps -----------------------------------------------------------------------------------

def input_stamp_seconds(sec: int, nanosec: int) -> float:
    """
    Return an input's header stamp in seconds.

    Raises InvalidInput (``invalid_stamp``) for a nanosec of 10^9 or more,
    which builtin_interfaces/Time does not allow.
    """
    if nanosec >= NS_PER_S:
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
        return STAMP_SEC_MAX, NS_PER_S - 1
    if t < STAMP_SEC_MIN:
        return STAMP_SEC_MIN, 0
    return stamp_parts_ns(int(round(t * 1e9)))


def stamp_parts_ns(time_ns: int) -> tuple:
    """Return :func:`stamp_parts` of an integer time in nanoseconds."""
    sec, nanosec = divmod(time_ns, NS_PER_S)
    if sec > STAMP_SEC_MAX:
        return STAMP_SEC_MAX, NS_PER_S - 1
    if sec < STAMP_SEC_MIN:
        return STAMP_SEC_MIN, 0
    return sec, nanosec


# -- frames -----------------------------------------------------------------------------------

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
            frames = {FRAME_FRD: None, FRAME_FLU: FLU}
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


DEFAULT_MOUNTING = Mounting()


def frame_rotation(frames: dict, frame_id: str, what: str):
    """
    Return the rotation of ``frames`` (a :attr:`Mounting.frames` entry) for ``frame_id``.

    Raises InvalidInput (``unknown_frame``) for a frame they do not hold.
    """
    try:
        return frames[frame_id]
    except KeyError:
        expected = ' or '.join(map(repr, frames))
        raise InvalidInput('unknown_frame',
                           f'{what}: frame_id {frame_id!r}: expected {expected}') from None


def turn(vector, rotation) -> np.ndarray:
    """Return ``rotation``·``vector`` (None: unturned; :data:`FLU`: y and z negated)."""
    v = np.asarray(vector, dtype=float)
    if rotation is None:
        return v
    if rotation is FLU:
        return v * _FLU_FROM_FRD
    return rotation @ v


def turn_covariance(cov3, rotation):
    """Return R·P·Rᵀ of a 3x3 covariance (None: unturned)."""
    if rotation is None:
        return cov3
    return rotation @ cov3 @ rotation.T


def check_covariance(cov, what: str, absent_marker: bool = False) -> None:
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


# -- records ----------------------------------------------------------------------------------

_LINEAR_BLOCK = (0, 1, 2, 6, 7, 8, 12, 13, 14)   # rows and columns 0-2 of a row-major 6x6


def air_data_record(t, frame, linear, covariance6x6, mounting=None) -> AirData:
    """Return the AirData of a TwistWithCovarianceStamped's stamp, frame, velocity, covariance."""
    rotation = frame_rotation((mounting or DEFAULT_MOUNTING).frames['air_data'], frame,
                              'air_data')
    block = [covariance6x6[i] for i in _LINEAR_BLOCK]
    check_covariance(block, 'air_data linear velocity')
    return AirData(t, turn(linear, rotation),
                   turn_covariance(np.array(block, dtype=float).reshape(3, 3), rotation))


def dynamic_pressure_record(t, pascal, variance) -> DynamicPressure:
    """Return the DynamicPressure of a FluidPressure's stamp, pressure and variance."""
    if not variance >= 0.0:          # 0: unknown (sensor_msgs/FluidPressure); NaN fails too
        raise InvalidInput('bad_covariance', f'dynamic pressure variance {variance!r}')
    return DynamicPressure(t, float(pascal), float(variance))


def static_pressure_record(t, pascal, variance) -> StaticPressure:
    """Return the StaticPressure of a FluidPressure's stamp, pressure and variance."""
    if not variance >= 0.0:          # 0: unknown (sensor_msgs/FluidPressure); NaN fails too
        raise InvalidInput('bad_covariance', f'static pressure variance {variance!r}')
    return StaticPressure(t, float(pascal), float(variance))


def temperature_record(t, celsius, variance) -> AirTemperature:
    """Return the AirTemperature (K) of a Temperature's stamp, temperature (°C) and variance."""
    if not variance >= 0.0:          # 0: unknown (sensor_msgs/Temperature); NaN fails too
        raise InvalidInput('bad_covariance', f'temperature variance {variance!r}')
    return AirTemperature(t, float(celsius) + CELSIUS_ZERO_K, float(variance))


def imu_record(t, frame, angular_velocity, angular_velocity_covariance, linear_acceleration,
               linear_acceleration_covariance, mounting=None) -> ImuSample:
    """Return the ImuSample of an Imu's stamp, frame, rates, specific force and covariances."""
    rotation = frame_rotation((mounting or DEFAULT_MOUNTING).frames['imu'], frame, 'imu')
    check_covariance(angular_velocity_covariance, 'imu angular_velocity', True)
    check_covariance(linear_acceleration_covariance, 'imu linear_acceleration', True)
    return ImuSample(t, turn(angular_velocity, rotation), turn(linear_acceleration, rotation))


def controls_record(t, names, positions, mounting=None) -> Controls:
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


def thrust_record(t, frame, force, moment) -> Thrust:
    """Return the Thrust of a WrenchStamped's stamp, frame (``base_link[_frd]``), force, torque."""
    rotation = frame_rotation(DEFAULT_MOUNTING.frames['imu'], frame, 'thrust')
    return Thrust(t, turn(force, rotation), turn(moment, rotation))
