"""
aerostate_ros: real-time unsteady aerodynamic state estimation at high angle of attack.

The package is a ROS-free core (model, estimation, identification, simulation,
bag I/O) with a thin rclpy layer on top. The aerodynamic model is the
state-space representation of Goman & Khrabrov (1994).
"""

__version__ = '0.1.0'
