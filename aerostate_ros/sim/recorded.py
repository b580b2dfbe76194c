"""
A synthesized run written as a flight-test recorder would write it (``synth --recorded``).

The same truth and sensor models as every synthesized bag
(:mod:`aerostate_ros.sim.sensors`), laid out the way ``ros2 bag record``
writes a real aircraft's data instead of this project's layout:

* absolute topic names (``/imu``, ``/air_data``, ``/control_surfaces``) and
  no ``aerostate`` metadata record: nothing in the bag names the preset,
  the configuration or the sensors;
* the IMU in its own frame ``imu_link`` (REP-145), mounted as
  :data:`RECORDED_LAYOUT` says: a lever arm from the CG (its accelerometer
  reads f + ω̇ × r + ω × (ω × r)) and a rotation from the body axes;
* the air data in ``base_link`` (FLU, REP-103), from the nose boom;
* no dynamic-pressure topic; instead the air-data computer's static
  pressure (``/air_data/static_pressure``, sensor_msgs/FluidPressure, Pa)
  and outside air temperature (``/air_data/temperature``,
  sensor_msgs/Temperature, °C), from which ρ = p/(R·T);
* control surfaces with extra joints (``flaps``, ``elevator_trim_tab``,
  fixed during a maneuver) in another order;
* each message logged at its receive time, its header stamp plus a
  transport delay drawn uniformly in [``delay_s``] (seeded), in receive order;
* truth topics (``/truth/...``) only when asked for.

The mounting is REP-103's static transform ``base_link → imu_link``:
``imu_translation_m`` is the IMU's origin in ``base_link`` (x forward,
y left, z up) and ``imu_rpy_deg`` the roll, pitch, yaw (fixed axes X, Y, Z)
of ``imu_link`` in ``base_link``, so that v_base_link = R(rpy)·v_imu_link.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from aerostate_ros import records
from aerostate_ros.sim.sensors import shift_stamp
from aerostate_ros.wire.fields import FLU, rotation_from_rpy
from aerostate_ros.wire.messages import (
    air_data_to_msg,
    coefficients_to_msg,
    flow_state_to_msg,
    imu_to_msg,
    static_pressure_to_msg,
    temperature_to_msg,
)
import numpy as np

SPECIFIC_GAS_CONSTANT = records.SPECIFIC_GAS_CONSTANT
_SEA_LEVEL_TEMPERATURE = 288.15         # K
_SEA_LEVEL_DENSITY = 1.225              # kg/m³
# ISA troposphere: ρ/ρ0 = (T/T0)^(g/(L·R) − 1), lapse L = 0.0065 K/m.
_DENSITY_EXPONENT = 9.80665 / (0.0065 * SPECIFIC_GAS_CONSTANT) - 1.0


def isa_temperature(density):
    """Outside air temperature (K) of the ISA troposphere at density ρ."""
    return _SEA_LEVEL_TEMPERATURE * (np.asarray(density) / _SEA_LEVEL_DENSITY) ** (
        1.0 / _DENSITY_EXPONENT)


@dataclass(frozen=True)
class RecordedLayout:
    """Topic names, frames, IMU mounting and extra joints of a recorded-style bag."""

    imu_topic: str = '/imu'
    air_data_topic: str = '/air_data'
    controls_topic: str = '/control_surfaces'
    static_pressure_topic: str = '/air_data/static_pressure'
    temperature_topic: str = '/air_data/temperature'
    truth_prefix: str = '/'
    imu_frame: str = 'imu_link'
    air_data_frame: str = records.FRAME_FLU
    imu_translation_m: tuple = (1.2, -0.35, -0.25)
    imu_rpy_deg: tuple = (0.0, 2.0, 90.0)
    # (name, position in rad or None for the surface of that name), in message order
    joints: tuple = (('flaps', 0.0), ('elevator', None), ('elevator_trim_tab', -0.02),
                     ('aileron', None), ('rudder', None))
    delay_s: tuple = (2.0e-4, 2.0e-3)

    @property
    def imu_position_frd(self) -> np.ndarray:
        """Return the IMU's lever arm from the CG, body FRD, m."""
        return np.asarray(self.imu_translation_m, dtype=float) * np.diag(FLU)

    @property
    def imu_rotation_frd(self) -> np.ndarray:
        """R with v_base_link_frd = R·v_imu_link."""
        rpy = [math.radians(a) for a in self.imu_rpy_deg]
        return FLU @ rotation_from_rpy(*rpy)

    @property
    def imu_rotation_rpy_frd_deg(self) -> tuple:
        """Roll, pitch, yaw (z-y-x, deg) of the imu_link axes in the body frame FRD."""
        from scipy.spatial.transform import Rotation
        rotation = Rotation.from_matrix(self.imu_rotation_frd)
        yaw, pitch, roll = rotation.as_euler('ZYX', degrees=True)
        return (float(roll), float(pitch), float(yaw))


RECORDED_LAYOUT = RecordedLayout()


def _imu_msg(record, layout, rotation, gyro_var, accel_var):
    sensor = records.ImuSample(record.t, rotation.T @ record.angular_velocity,
                               rotation.T @ record.linear_acceleration)
    # frame_id set after conversion: imu_to_msg converts only the body frames
    msg = imu_to_msg(sensor, records.FRAME_FRD, gyro_var, accel_var)
    msg.header.frame_id = layout.imu_frame
    return msg


def _controls_msg(record, layout):
    from sensor_msgs.msg import JointState
    msg = JointState()
    ns = int(round(record.t * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    msg.name = [name for name, _ in layout.joints]
    msg.position = [float(getattr(record, name) if fixed is None else fixed)
                    for name, fixed in layout.joints]
    return msg


def _pressure_msgs(record, density, layout):
    """Return the (static pressure, temperature) messages of one air-data sample at density ρ."""
    kelvin = float(isa_temperature(density))
    pressure = records.StaticPressure(record.t, float(density * SPECIFIC_GAS_CONSTANT * kelvin))
    return (static_pressure_to_msg(pressure, layout.air_data_frame),
            temperature_to_msg(records.AirTemperature(record.t, kelvin),
                               layout.air_data_frame))


def recorded_messages(synthesis, seed: int, layout: RecordedLayout = RECORDED_LAYOUT,
                      truth: bool = False) -> list:
    """
    (log_time_ns, topic, message) of a synthesized run in the recorded layout, in log order.

    ``synthesis`` is a :class:`~aerostate_ros.sim.presets.Synthesis` whose
    sensors were sampled with ``imu_position`` = ``layout.imu_position_frd``;
    ``seed`` draws the transport delays. Stamps and log times count from
    the synthesis' ``start_time_s``.
    """
    streams = synthesis.streams
    spec = streams.spec
    rotation = layout.imu_rotation_frd
    gyro_var, accel_var = spec.gyro_noise ** 2, spec.accel_noise ** 2
    density = np.interp([r.t for r in streams.air_data], synthesis.truth.t,
                        synthesis.truth.density)
    out = []
    for record in streams.imu:
        out.append((record.t, layout.imu_topic,
                    _imu_msg(record, layout, rotation, gyro_var, accel_var)))
    for record, rho in zip(streams.air_data, density):
        out.append((record.t, layout.air_data_topic,
                    air_data_to_msg(record, layout.air_data_frame)))
        pressure, temperature = _pressure_msgs(record, float(rho), layout)
        out.append((record.t, layout.static_pressure_topic, pressure))
        out.append((record.t, layout.temperature_topic, temperature))
    for record in streams.controls:
        out.append((record.t, layout.controls_topic, _controls_msg(record, layout)))
    if truth:
        prefix = layout.truth_prefix
        for record in streams.truth_air_data:
            out.append((record.t, prefix + records.TOPIC_TRUTH_AIR_DATA,
                        air_data_to_msg(record, records.FRAME_FRD)))
        for record in streams.truth_flow_state:
            out.append((record.t, prefix + records.TOPIC_TRUTH_FLOW_STATE,
                        flow_state_to_msg(record)))
        for record in streams.truth_coefficients:
            out.append((record.t, prefix + records.TOPIC_TRUTH_COEFFICIENTS,
                        coefficients_to_msg(record)))
    delays = np.random.default_rng(np.random.SeedSequence([seed, 0x7ec0])).uniform(
        *layout.delay_s, size=len(out))
    start_ns = synthesis.start_time_s * 1_000_000_000
    timed = [(int(round((t + delay) * 1e9)) + start_ns, i, topic, msg)
             for i, ((t, topic, msg), delay) in enumerate(zip(out, delays))]
    for _, _, _, msg in timed:
        shift_stamp(msg, start_ns)
    timed.sort(key=lambda item: (item[0], item[1]))
    return [(log_ns, topic, msg) for log_ns, _, topic, msg in timed]


__all__ = ['RECORDED_LAYOUT', 'RecordedLayout', 'SPECIFIC_GAS_CONSTANT', 'isa_temperature',
           'recorded_messages']
