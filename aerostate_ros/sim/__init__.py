"""Truth simulations for synthesized flight and wind-tunnel data (ROS-free).

Flight: :func:`simulate_flight` flies a named maneuver of
:data:`FLIGHT_PRESETS` in JSBSim with the Goman–Khrabrov aerodynamics of
the library and returns a :class:`FlightHistory` (:mod:`.flight`).
"""

from aerostate_ros.sim.flight import FLIGHT_PRESETS, FlightHistory, FlightPreset, simulate_flight

__all__ = ["FLIGHT_PRESETS", "FlightHistory", "FlightPreset", "simulate_flight"]
