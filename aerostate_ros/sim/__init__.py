"""
Truth simulations for synthesized flight and wind-tunnel data (ROS-free).

Flight: :func:`simulate_flight` flies a named maneuver of
:data:`FLIGHT_PRESETS` in JSBSim with the Goman–Khrabrov aerodynamics of
the library and returns a :class:`FlightHistory` (:mod:`.flight`).
"""

from aerostate_ros.sim.flight import FLIGHT_PRESETS, FlightHistory, FlightPreset, simulate_flight

__all__ = ['FLIGHT_PRESETS', 'FlightHistory', 'FlightPreset', 'simulate_flight']

# Synthesis: wind-tunnel rigs (.tunnel), sensor models (.sensors), the preset
# registry of flight and tunnel runs (.presets), consistency reduction (.consistency).
from aerostate_ros.sim.presets import get_preset, Preset, PRESETS, Synthesis, synthesize
from aerostate_ros.sim.sensors import FLIGHT_SENSORS, SensorSpec, TUNNEL_SENSORS
from aerostate_ros.sim.truth import TruthHistory

__all__ += ['FLIGHT_SENSORS', 'PRESETS', 'Preset', 'SensorSpec', 'Synthesis', 'TUNNEL_SENSORS',
            'TruthHistory', 'get_preset', 'synthesize']
