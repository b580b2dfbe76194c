"""
The records of the topic contract as rclpy message objects, and back.

The ``*_to_msg`` functions build the messages of the topic contract
(README, "Topic contract") that synthesis writes into bags; the
``*_from_msg`` functions read an input message into its record through the
same builders, checks and frames as the CDR readers of
:mod:`aerostate_ros.wire.cdr` (:mod:`aerostate_ros.wire.fields`). Message
classes only, no DDS.
"""

from __future__ import annotations

from aerostate_ros.records import (
    AirData,
    AirTemperature,
    CELSIUS_ZERO_K,
    Coefficients,
    CONTROL_NAMES,
    Controls,
    DynamicPressure,
    FlowStateTruth,
    FRAME_FRD,
    ImuSample,
    StaticPressure,
    Thrust,
)
from aerostate_ros.wire.fields import (
    air_data_record,
    controls_record,
    DEFAULT_MOUNTING,
    dynamic_pressure_record,
    frame_rotation,
    imu_record,
    input_stamp_seconds,
    stamp_parts,
    static_pressure_record,
    temperature_record,
    thrust_record,
    turn,
    turn_covariance,
)
import numpy as np


def stamp_to_seconds(stamp) -> float:
    """Return a builtin_interfaces/Time in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t: float):
    """Return the builtin_interfaces/Time nearest ``t`` seconds (:func:`stamp_parts`)."""
    from builtin_interfaces.msg import Time
    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


def _input_stamp(stamp) -> float:
    return input_stamp_seconds(stamp.sec, stamp.nanosec)


def _header(msg_header, t, frame_id):
    msg_header.stamp.sec, msg_header.stamp.nanosec = stamp_parts(t)
    msg_header.frame_id = frame_id


def air_data_to_msg(record: AirData, frame_id: str = FRAME_FRD):
    from geometry_msgs.msg import TwistWithCovarianceStamped
    msg = TwistWithCovarianceStamped()
    _header(msg.header, record.t, frame_id)
    rotation = frame_rotation(DEFAULT_MOUNTING.frames['air_data'], frame_id, 'air_data')
    v = turn(record.velocity, rotation)   # FRD↔FLU is its own inverse
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = map(float, v)
    cov = np.zeros((6, 6))
    cov[:3, :3] = turn_covariance(np.asarray(record.covariance, float), rotation)
    msg.twist.covariance = [float(c) for c in cov.ravel()]
    return msg


def air_data_from_msg(msg, mounting=None) -> AirData:
    lin = msg.twist.twist.linear
    return air_data_record(_input_stamp(msg.header.stamp), msg.header.frame_id,
                           [lin.x, lin.y, lin.z], msg.twist.covariance, mounting)


def _fluid_pressure_to_msg(record, frame_id: str):
    """sensor_msgs/FluidPressure of a record with ``t``, ``pascal`` and ``variance``."""
    from sensor_msgs.msg import FluidPressure
    msg = FluidPressure()
    _header(msg.header, record.t, frame_id)
    msg.fluid_pressure = float(record.pascal)
    msg.variance = float(record.variance)
    return msg


def dynamic_pressure_to_msg(record: DynamicPressure, frame_id: str = FRAME_FRD):
    return _fluid_pressure_to_msg(record, frame_id)


def dynamic_pressure_from_msg(msg, mounting=None) -> DynamicPressure:
    return dynamic_pressure_record(_input_stamp(msg.header.stamp), msg.fluid_pressure,
                                   msg.variance)


def static_pressure_to_msg(record: StaticPressure, frame_id: str = FRAME_FRD):
    return _fluid_pressure_to_msg(record, frame_id)


def static_pressure_from_msg(msg, mounting=None) -> StaticPressure:
    return static_pressure_record(_input_stamp(msg.header.stamp), msg.fluid_pressure,
                                  msg.variance)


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
    return temperature_record(_input_stamp(msg.header.stamp), msg.temperature, msg.variance)


def imu_to_msg(record: ImuSample, frame_id: str = FRAME_FRD, gyro_variance=0.0,
               accel_variance=0.0):
    from sensor_msgs.msg import Imu
    msg = Imu()
    _header(msg.header, record.t, frame_id)
    rotation = frame_rotation(DEFAULT_MOUNTING.frames['imu'], frame_id, 'imu')
    w = turn(record.angular_velocity, rotation)
    a = turn(record.linear_acceleration, rotation)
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
    return imu_record(_input_stamp(msg.header.stamp), msg.header.frame_id,
                      [w.x, w.y, w.z], msg.angular_velocity_covariance,
                      [a.x, a.y, a.z], msg.linear_acceleration_covariance, mounting)


def controls_to_msg(record: Controls):
    from sensor_msgs.msg import JointState
    msg = JointState()
    _header(msg.header, record.t, '')
    msg.name = list(CONTROL_NAMES)
    msg.position = [float(record.elevator), float(record.aileron), float(record.rudder)]
    return msg


def controls_from_msg(msg, mounting=None) -> Controls:
    return controls_record(_input_stamp(msg.header.stamp), list(msg.name), msg.position,
                           mounting)


def thrust_to_msg(record: Thrust, frame_id: str = FRAME_FRD):
    from geometry_msgs.msg import WrenchStamped
    msg = WrenchStamped()
    _header(msg.header, record.t, frame_id)
    rotation = frame_rotation(DEFAULT_MOUNTING.frames['imu'], frame_id, 'thrust')
    f, m = turn(record.force, rotation), turn(record.moment, rotation)
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = map(float, f)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = map(float, m)
    return msg


def thrust_from_msg(msg, mounting=None) -> Thrust:
    """
    Return the thrust of a WrenchStamped in ``base_link_frd`` or ``base_link``.

    Force and moment at the CG.
    """
    f, m = msg.wrench.force, msg.wrench.torque
    return thrust_record(_input_stamp(msg.header.stamp), msg.header.frame_id,
                         (f.x, f.y, f.z), (m.x, m.y, m.z))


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
