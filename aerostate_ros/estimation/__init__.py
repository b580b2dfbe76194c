"""Online estimation of the Goman–Khrabrov flow states (ROS-free).

:class:`FlowStateEstimator` turns air-data, dynamic-pressure, IMU and
control-surface records into :class:`Estimate` s; :class:`EstimatorSettings`
holds its configuration (``config/estimator.yaml``); :class:`ReorderBuffer`
puts records in stamp order. Bag replay without ROS, its CSV, summary and
plot are in :mod:`aerostate_ros.replay.direct` and
:mod:`aerostate_ros.replay.report`.
"""

from aerostate_ros.estimation.estimator import Estimate, FlowStateEstimator
from aerostate_ros.estimation.reorder import ReorderBuffer
from aerostate_ros.estimation.settings import EstimatorSettings, resolve_config

__all__ = ['Estimate', 'EstimatorSettings', 'FlowStateEstimator', 'ReorderBuffer',
           'resolve_config']
