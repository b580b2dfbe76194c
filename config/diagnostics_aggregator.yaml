# diagnostic_aggregator analyzers grouping the estimator node's /diagnostics statuses:
#   ros2 run diagnostic_aggregator aggregator_node --ros-args --params-file \
#     $(ros2 pkg prefix aerostate_ros)/share/aerostate_ros/config/diagnostics_aggregator.yaml
# (/diagnostics_agg; rqt_robot_monitor shows the tree). The statuses are named
# "aerostate_estimator: <concern>", their hardware_id the node's fully qualified name.
# The stall margin is a flight condition, a group of its own beside the estimator's health:
# WARN by default (margin_warn_level, margin_error_level), never an error of the system.
analyzers:
  ros__parameters:
    path: Aircraft
    estimator:
      type: diagnostic_aggregator/AnalyzerGroup
      path: Aerostate estimator
      analyzers:
        inputs:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Inputs
          startswith: ['aerostate_estimator: input ']
        filter:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Filter
          startswith: ['aerostate_estimator: filter']
        measurements:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Measurements
          startswith: ['aerostate_estimator: measurement ']
    flight_condition:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Flight condition
      startswith: ['aerostate_estimator: stall margin']
