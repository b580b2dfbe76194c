"""
The ROS 2 side: the ``estimator`` node.

* :mod:`aerostate_ros.ros.estimator_node` -- :class:`EstimatorNode` and the
  ``estimator`` executable's ``main()`` (entered through :func:`estimator_main`);
* :mod:`aerostate_ros.ros.parameters` -- its ROS parameters, declared from
  :class:`~aerostate_ros.estimation.EstimatorSettings`;
* :mod:`aerostate_ros.ros.diagnostics` -- its ``/diagnostics`` statuses.

The replay of bags through the node (``aerostate replay`` without
``--direct``) is :mod:`aerostate_ros.replay.through_node`.

Everything else in the package is ROS-free; message conversion is in
:mod:`aerostate_ros.wire`.
"""

import os
import sys

# With this environment variable set, the executable writes STARTING_LINE on stderr the
# moment its own code runs: from there on a Ctrl-C is its to handle (tests wait for it).
ANNOUNCE_START = 'AEROSTATE_ANNOUNCE_START'
STARTING_LINE = 'estimator: starting'


def estimator_main(args=None) -> int:
    """
    Run the ``estimator`` executable: :func:`aerostate_ros.ros.estimator_node.main`.

    ``--help`` is answered from the parameters' metadata before the node's
    modules load; they are imported here, so that a Ctrl-C while rclpy,
    numpy and scipy load ends it as quietly as a Ctrl-C while the node runs:
    exit status 0, no traceback (it is held until the modules have loaded,
    then taken). That holds from this function's first line
    on; a Ctrl-C before it (the interpreter starting, the console-script
    wrapper importing this package, a few tens of milliseconds) is Python's
    own: a KeyboardInterrupt traceback.
    """
    from aerostate_ros.interrupts import interrupts_held
    try:
        with interrupts_held() as (caught, _):
            if os.environ.get(ANNOUNCE_START):
                print(STARTING_LINE, file=sys.stderr, flush=True)
            from aerostate_ros.errors import AerostateError
            from aerostate_ros.ros import parameters
        if caught:
            return 0
        # --help answers before the node's modules (the filter, scipy) load; a bad --params
        # file is refused here too.
        try:
            parameters.parse_command_line(sys.argv if args is None else args)
        except AerostateError as exc:
            print(f'estimator: error: {exc}', file=sys.stderr)
            return 2
        with interrupts_held() as (caught, _):
            from aerostate_ros.ros.estimator_node import main
        if caught:
            return 0
        return main(args)
    except KeyboardInterrupt:
        return 0
