"""
The options every bag-reading command shares: ``--params FILE`` and ``--remap FROM:=TO``.

``--params`` names the estimator parameter file (the node's
``--params-file``, default the packaged ``config/estimator.yaml``), the one
description of the aircraft's instruments: topics, mounting, noise,
expected rates, joint names. ``--remap`` renames an input topic in the
ROS spelling (``imu:=/fmu/imu``).
"""

from __future__ import annotations

import sys

from aerostate_ros.errors import AerostateError


def add_input_arguments(parser) -> None:
    """Add ``--params`` and ``--remap`` to a command's parser."""
    parser.add_argument('--params', metavar='FILE',
                        help='estimator parameter file: the instruments (topics, mounting, '
                             'noise, rates, joint names) and the estimator (default: the '
                             'packaged config/estimator.yaml)')
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='rename an input topic, ROS spelling (e.g. imu:=/fmu/imu); '
                             'repeatable')


def bag_settings(bag, params=None):
    """
    Return (settings, note) of the parameter file ``params`` and ``bag``'s metadata.

    :func:`~aerostate_ros.estimation.settings.load_parameters` with the
    bag's ``sensor_spec`` (the packaged parameters if ``params`` is None);
    ``note``: the one line on what the bag says otherwise, or None.
    """
    from aerostate_ros.bag import BagReader
    from aerostate_ros.estimation.settings import load_parameters

    metadata = {}
    try:
        with BagReader(bag) as reader:
            metadata = reader.metadata()
    except AerostateError:   # the command's own read reports a bad bag (or salvages it)
        pass
    return load_parameters(params, metadata, source=str(bag))


def input_settings(args, bag):
    """
    Return (settings, remapping rules) of ``--params`` and ``--remap`` for ``bag``.

    A bag's ``sensor_spec`` that differs from the parameter file is one line on stderr.
    """
    from aerostate_ros.inputs import parse_remaps

    remaps = parse_remaps(args.remap)
    settings, note = bag_settings(bag, args.params)
    if note:
        print(note, file=sys.stderr)
    return settings, remaps


def require_density(bag, settings, remaps, params) -> None:
    """
    Refuse (AerostateError, one line) a bag whose air density nothing gives.

    :func:`aerostate_ros.inputs.density_problem`: no dynamic pressure, no
    static pressure and temperature, and ``density_kgpm3`` not set in the
    parameter file ``params``.
    """
    from aerostate_ros.bag import BagReader
    from aerostate_ros.estimation.settings import parameter_file_sets
    from aerostate_ros.inputs import density_problem

    try:
        with BagReader(bag) as reader:
            topics = reader.topics()
    except AerostateError:   # the command's own read reports a bad bag (or salvages it)
        return
    problem = density_problem(topics, settings, remaps,
                              parameter_file_sets(params, 'density_kgpm3'), source=str(bag))
    if problem is not None:
        raise AerostateError(problem)
