"""
Benchmarks, soaks and calibration of aerostate_ros (not installed with the package).

Run from the repository's top folder: ``python -m benchmarks`` (``make bench``)
runs every registered benchmark and prints one table; ``--list``, ``--only
NAME``, ``--quick``, ``--long``. The suites register into
:mod:`benchmarks.registry`:

* :mod:`benchmarks.model` -- the flow-state model's step and outputs;
* :mod:`benchmarks.estimation` -- the filter and the estimator core (and, as
  ``python -m benchmarks.estimation``, the accuracy report);
* :mod:`benchmarks.node` -- the ROS node: replay, relay comparison, latency;
* :mod:`benchmarks.soak` -- hours through the core, minutes through the node;
* :mod:`benchmarks.startup` -- start-up of the command-line entry points;
* :mod:`benchmarks.campaign` -- a campaign of replays on one and two workers.

:mod:`benchmarks.calibration` (``python -m benchmarks.calibration``) runs the
output-error fit over many seeds; :mod:`benchmarks.model_error` and
:mod:`benchmarks.node_fuzz` are scripts of their own. Method, machine and dated figures:
``doc/benchmarks.md``.
"""
