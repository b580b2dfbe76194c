"""The ROS 2 side: the ``estimator`` node and replay of bags through it.

* :mod:`aerostate_ros.ros.estimator_node` -- :class:`EstimatorNode` and the
  ``estimator`` executable's ``main()``;
* :mod:`aerostate_ros.ros.parameters` -- its ROS parameters, declared from
  :class:`~aerostate_ros.estimation.EstimatorSettings`;
* :mod:`aerostate_ros.ros.diagnostics` -- its ``/diagnostics`` statuses;
* :mod:`aerostate_ros.ros.replay` -- player, recorder and the in-process
  replay behind ``aerostate replay`` (without ``--direct``).

Everything else in the package is ROS-free; message conversion is in
:mod:`aerostate_ros.records`.
"""
