"""
Replay of recorded bags through the estimator, and what a replay produced.

* :mod:`aerostate_ros.replay.direct` -- the bag's inputs through the estimator
  core in this process, without ROS (``aerostate replay --direct``), and
  :class:`~aerostate_ros.replay.direct.ReplayResult`, the one result type of
  every replay;
* :mod:`aerostate_ros.replay.through_node` -- player, estimator node and
  recorder on a private rclpy context (``aerostate replay``; imports rclpy);
* :mod:`aerostate_ros.replay.report` -- a result's CSV, summary table and plot;
* :mod:`aerostate_ros.replay.campaign` -- many bags' replays on Dask
  distributed, and the campaign's table and plot.

Importing this package imports none of them (and no rclpy).
"""
