"""
The Goman–Khrabrov state-space models (ROS-free).

One abstraction (:class:`StateSpaceModel`, Eq. 1) and its instances:
:class:`Airfoil` (Eqs. 2–4), :class:`DeltaWing` and :class:`DeltaWingRoll`
(Eqs. 5–12), :class:`Aircraft` (Eqs. 9–14). :func:`load_model` builds one
from a configuration file in ``config/``.
"""

from aerostate_ros.model.aircraft import Aircraft, COEFFICIENTS
from aerostate_ros.model.airfoil import Airfoil
from aerostate_ros.model.base import Inputs, RelaxationModel, StateSpaceModel
from aerostate_ros.model.config import build_model, load_model
from aerostate_ros.model.delta_wing import DeltaWing, DeltaWingRoll
from aerostate_ros.model.flow_state import (
    FlowStateDynamics,
    SeparationModel,
    SmoothSeparation,
    TabulatedSeparation,
)

__all__ = ['Aircraft', 'Airfoil', 'COEFFICIENTS', 'DeltaWing', 'DeltaWingRoll',
           'FlowStateDynamics', 'Inputs', 'RelaxationModel', 'SeparationModel',
           'SmoothSeparation', 'StateSpaceModel', 'TabulatedSeparation', 'build_model',
           'load_model']
