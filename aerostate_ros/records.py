"""
Sensor and truth records of the topic contract: plain data types, their topics and frames.

The core (estimator, synthesis, identification) works on these plain
records, in SI units, radians and the body frame FRD (PX4/MAVROS
``base_link_frd``). Which record travels on which topic, as which message
type, is :data:`TOPIC_TYPES` (README, "Topic contract"); the records are
converted from and to those messages only in :mod:`aerostate_ros.wire`
(CDR bytes in :mod:`~aerostate_ros.wire.cdr`, rclpy message objects in
:mod:`~aerostate_ros.wire.messages`).

Frames: ``base_link`` is FLU (REP-103), ``base_link_frd`` FRD.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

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


def resolve_name(name: str, namespace: str = '/') -> str:
    """Make a topic name absolute as ROS resolves it: ``imu`` in ``/`` is ``/imu``."""
    name = name.strip()
    if name.startswith('/'):
        return '/' + name.strip('/')
    return namespace.rstrip('/') + '/' + name.strip('/')
