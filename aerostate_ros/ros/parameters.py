"""
The node's ROS parameters, declared from :class:`EstimatorSettings`' field metadata.

Every setting is one parameter of the same name. Its descriptor comes from
the field's metadata (the single source of truth): the description with
its unit, the range as a ``FloatingPointRange`` / ``IntegerRange`` (for
scalar numbers; lists state it in ``additional_constraints``), the choices
of a string, and ``read_only`` for the settings that define the filter's
structure (only ``runtime`` settings -- noise, gate, timeouts, margin
thresholds -- may change while the node runs). Defaults are the packaged
``config/estimator.yaml``; ``--params-file`` and ``-p`` override them.
"""

from __future__ import annotations

import argparse
import array
from dataclasses import fields
import json
import textwrap

from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import EstimatorSettings
from aerostate_ros.estimation.settings import NODE_NAME
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.utilities import remove_ros_args

SETTINGS_KEYS = EstimatorSettings.keys()
USAGE = (
    f'ROS 2 node {NODE_NAME}: estimates the Goman-Khrabrov flow state from air_data and imu '
    '(and, if published, air_data/dynamic_pressure and control_surfaces); publishes '
    'aero/coefficients, aero/coefficients_measured, aero/flow_state and /diagnostics; '
    'service ~/reset. --params FILE reads an estimator parameter file as `aerostate replay '
    "--params` does (the node's section or a flat mapping; -p after --ros-args overrides it). "
    'ROS arguments go after --ros-args, e.g. '
    'estimator --ros-args --params-file my_estimator.yaml -r __ns:=/ac1 -r imu:=/fmu/imu '
    '-p use_sim_time:=true '
    '(the defaults are the packaged share/aerostate_ros/config/estimator.yaml, keyed /** so '
    'that a copy applies under any namespace; ros2 pkg prefix aerostate_ros names the prefix)')


_TYPE_NAMES = {
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_STRING_ARRAY: 'string array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
}


def _parameter_type(field_type: str, meta: dict) -> int:
    if field_type == 'str':
        return ParameterType.PARAMETER_STRING
    if field_type == 'int':
        return ParameterType.PARAMETER_INTEGER
    if field_type == 'tuple':
        return (ParameterType.PARAMETER_STRING_ARRAY if meta['choices']
                else ParameterType.PARAMETER_DOUBLE_ARRAY)
    return ParameterType.PARAMETER_DOUBLE


def _field_types() -> dict:
    return {f.name: f.type for f in fields(EstimatorSettings)}


def descriptors() -> dict:
    """Return name -> ParameterDescriptor, in the order EstimatorSettings declares them."""
    types = _field_types()
    out = {}
    for name, meta in EstimatorSettings.parameters():
        kind = _parameter_type(types[name], meta)
        unit = f" [{meta['unit']}]" if meta['unit'] else ''
        descriptor = ParameterDescriptor(
            name=name, type=kind, description=meta['description'] + unit,
            read_only=not meta['runtime'])
        low, high = meta['range']
        constraints = []
        if meta['choices']:
            constraints.append('one of: ' + ', '.join(meta['choices']))
        if low is not None and high is not None:
            if kind == ParameterType.PARAMETER_DOUBLE:
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
            elif kind == ParameterType.PARAMETER_INTEGER:
                descriptor.integer_range = [
                    IntegerRange(from_value=int(low), to_value=int(high), step=1)]
            else:
                constraints.append(f'each element in [{low:g}, {high:g}]')
        if not meta['runtime']:
            constraints.append('set at start-up only')
        descriptor.additional_constraints = '; '.join(constraints)
        out[name] = descriptor
    return out


def plain(value):
    """Return a ROS parameter value as EstimatorSettings takes it (lists, not array.array)."""
    return list(value) if isinstance(value, (array.array, list, tuple)) else value


def declare_settings(node) -> EstimatorSettings:
    """
    Declare every setting on ``node`` (packaged defaults); return the validated settings.

    Raises one AerostateError listing every parameter whose override has
    the wrong type or is out of range, and every value that fails the
    settings' validation.
    """
    defaults = EstimatorSettings.default().to_dict()
    problems = []
    for name, descriptor in descriptors().items():
        try:
            node.declare_parameter(name, defaults[name], descriptor)
        except ParameterException as exc:   # wrong type, out of range: rclpy's reason
            problems.append(f'parameter {name}: '
                            + ' '.join(str(exc).split()).removesuffix(f': {name}'))
            node.declare_parameter(name, defaults[name], descriptor, ignore_override=True)
    values = {name: plain(node.get_parameter(name).value) for name in SETTINGS_KEYS}
    try:
        settings = EstimatorSettings.from_dict(values, source=f'{node.get_name()} parameters')
    except AerostateError as exc:
        problems.append(str(exc))
    if problems:
        raise AerostateError('; '.join(problems))
    return settings


LEVELS = ('OK', 'WARN', 'ERROR')
# the inputs, by the settings' timeout of each (no numpy here: ``--help`` answers fast)
_INPUT_NAMES = tuple(name.removesuffix('_timeout_s') for name in SETTINGS_KEYS
                     if name.endswith('_timeout_s') and name != 'rejection_timeout_s')
# The node's own parameters, beside the estimator's settings:
# name -> (default, description, range or choices, changeable at run time).
NODE_PARAMETERS = {
    'hardware_id': (
        '', "hardware_id of every /diagnostics status; '' for the node's fully qualified name",
        None, False),
    'input_loss_warn': (
        0.01, 'an input status turns WARN when more than this fraction of its messages is '
        'missing by their stamps in a period', (0.0, 1.0), True),
    **{f'{name}_expected_rate_hz': (
        0.0, f'the rate {name} messages are sent at, for the loss on /diagnostics; 0: learned '
        'from their stamps', (0.0, 1e5), True) for name in _INPUT_NAMES},
    'margin_warn_level': (
        'WARN', 'level of the stall margin status (a flight condition) below margin_warn',
        LEVELS, True),
    'margin_error_level': (
        'WARN', 'level of the stall margin status below margin_error (ERROR makes a stall an '
        "alarm on the crew's monitor)", LEVELS, True),
}


def node_descriptors() -> dict:
    """Name -> ParameterDescriptor of :data:`NODE_PARAMETERS`."""
    out = {}
    for name, (default, description, limits, runtime) in NODE_PARAMETERS.items():
        descriptor = ParameterDescriptor(
            name=name, description=description, read_only=not runtime,
            type=(ParameterType.PARAMETER_STRING if isinstance(default, str)
                  else ParameterType.PARAMETER_DOUBLE))
        if isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=limits[0], to_value=limits[1], step=0.0)]
        elif limits:
            descriptor.additional_constraints = 'one of: ' + ', '.join(limits)
        out[name] = descriptor
    return out


def node_parameter_problem(name: str, value) -> str | None:
    """Return why ``value`` is refused for the node parameter ``name``, or None."""
    limits = NODE_PARAMETERS[name][2]
    if isinstance(NODE_PARAMETERS[name][0], str) and limits and value not in limits:
        return f"parameter {name}: {value!r} is not one of {', '.join(limits)}"
    return None


def declare_node_parameters(node) -> dict:
    """
    Declare :data:`NODE_PARAMETERS` on ``node``; return name -> value.

    Raises one AerostateError naming every invalid one.
    """
    problems, values = [], {}
    for name, descriptor in node_descriptors().items():
        default = NODE_PARAMETERS[name][0]
        try:
            values[name] = node.declare_parameter(name, default, descriptor).value
        except ParameterException as exc:
            problems.append(f'parameter {name}: '
                            + ' '.join(str(exc).split()).removesuffix(f': {name}'))
            continue
        problem = node_parameter_problem(name, values[name])
        if problem:
            problems.append(problem)
    if problems:
        raise AerostateError('; '.join(problems))
    return values


def parameters_help() -> str:
    """Return the parameter list for ``estimator --help``."""
    defaults = EstimatorSettings.default().to_dict()
    lines = ['parameters (--ros-args -p NAME:=VALUE or --params-file FILE; '
             '* = changeable at run time):']
    defaults.update({name: p[0] for name, p in NODE_PARAMETERS.items()})
    for name, d in {**descriptors(), **node_descriptors()}.items():
        marker = ' ' if d.read_only else '*'
        lines.append(f'  {marker} {name} ({_TYPE_NAMES[d.type]}, default {defaults[name]!r})')
        lines.append(f'      {d.description}')
        if d.floating_point_range:
            r = d.floating_point_range[0]
            lines.append(f'      range [{r.from_value:g}, {r.to_value:g}]')
        if d.integer_range:
            r = d.integer_range[0]
            lines.append(f'      range [{r.from_value}, {r.to_value}]')
        extra = d.additional_constraints.replace('; set at start-up only', '').replace(
            'set at start-up only', '')
        if extra:
            lines.append(f'      {extra}')
    return '\n'.join(lines)


def argument_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """
    Return the parser of the non-ROS arguments.

    They are --help (which lists the parameters) and --params.
    """
    parser = argparse.ArgumentParser(
        prog=prog, description=textwrap.fill(description, 79), epilog=parameters_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--params', metavar='FILE',
                        help='estimator parameter file, read as every aerostate command reads '
                             "it (--params): the node's section or a flat mapping")
    return parser


def parse_command_line(argv) -> list:
    """
    Parse the ``estimator`` executable's arguments outside ``--ros-args``; return rclpy's.

    ``--help`` prints the usage and every parameter and exits (status 0);
    ``--params FILE`` becomes ROS overrides (:func:`with_parameter_file`);
    anything else exits with status 2.
    """
    options = argument_parser('estimator', USAGE).parse_args(remove_ros_args(argv)[1:])
    return list(argv) if options.params is None else with_parameter_file(argv, options.params)


def _ros_value(value) -> str:
    """Return a setting as the YAML value of a ``-p NAME:=VALUE`` override."""
    if isinstance(value, str):
        return json.dumps(value)        # a YAML string, whatever it spells
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_ros_value(v) for v in value) + ']'
    return repr(value)


def with_parameter_file(argv: list, path) -> list:
    """
    Return ``argv`` with the settings of parameter file ``path`` as ROS overrides.

    The file is read by :func:`~aerostate_ros.estimation.settings.load_parameters`
    (so it is checked as the aerostate commands check it: one AerostateError
    naming every bad key); its values go in as ``-p`` overrides before the
    user's own ROS arguments, which therefore still override them.
    """
    from aerostate_ros.estimation.settings import load_parameters
    settings, _ = load_parameters(path)
    overrides = [arg for name, value in settings.to_dict().items()
                 for arg in ('-p', f'{name}:={_ros_value(value)}')]
    rest, skip = [], False
    for arg in argv[1:]:
        if skip:
            skip = False
        elif arg == '--params':
            skip = True
        elif not arg.startswith('--params='):
            rest.append(arg)
    return [argv[0], '--ros-args', *overrides, '--', *rest]
