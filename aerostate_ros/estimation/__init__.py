"""
Online estimation of the Goman–Khrabrov flow states (ROS-free).

:class:`FlowStateEstimator` turns air-data, dynamic-pressure, IMU and
control-surface records into :class:`Estimate` s; :class:`EstimatorSettings`
holds its configuration (``config/estimator.yaml``); :class:`ReorderBuffer`
puts records in stamp order. Bag replay without ROS, its CSV, summary and
plot are in :mod:`aerostate_ros.replay`.

The names load on first use (PEP 562), so that reading the settings -- as
``estimator --help`` does -- does not load the filter and scipy.
"""

import importlib

_EXPORTS = {
    'AidSourceStatus': 'aerostate_ros.estimation.aid_source',
    'EstimatorHealth': 'aerostate_ros.estimation.aid_source',
    'Estimate': 'aerostate_ros.estimation.estimator',
    'FlowStateEstimator': 'aerostate_ros.estimation.estimator',
    'ReorderBuffer': 'aerostate_ros.estimation.reorder',
    'EstimatorSettings': 'aerostate_ros.estimation.settings',
    'resolve_config': 'aerostate_ros.estimation.settings',
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    """Import ``name`` from its module on first use."""
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
