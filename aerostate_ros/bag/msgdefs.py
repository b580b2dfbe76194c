r"""
Message type names and the ``ros2msg`` schema text rosbag2 stores in MCAP.

rosbag2 (Jazzy, ``rosbag2_cpp::LocalMessageDefinitionSource::get_full_text``)
stores, for each topic type, the installed ``share/<pkg>/msg/<Type>.msg`` file
verbatim followed by every message type it depends on, depth first, each
dependency once::

    <root .msg text>
    \n================================================================================\n
    MSG: <pkg>/<Type>\n
    <dependency .msg text>
    ...

Per message, its direct dependencies are visited in sorted order (rosbag2 keeps
them in a ``std::set<std::string>``), and the name after ``MSG:`` is the field
type as written in the .msg file (``std_msgs/Header``), or ``<pkg>/<Type>`` for
a type from the same package written without a package. The root type itself is
not repeated.

rosbag2 finds dependencies with a regular expression over the raw text; this
module parses the .msg lines instead (type token at the start of each
non-comment line), which gives the same dependency sets for well-formed .msg
files (test/test_bag_io.py checks that over every installed .msg file).

The .msg files are found the way ``ament_index`` finds package share
directories (``AMENT_PREFIX_PATH``), and, for the pip-installed ROS wheels this
project's venv uses (no ``AMENT_PREFIX_PATH``), under the installation prefix
of the message package's Python module or ``sys.prefix``.
"""

from __future__ import annotations

from functools import lru_cache
import importlib
import importlib.util
import json
import os
from pathlib import Path
import re
import sys

from aerostate_ros.errors import AerostateError

DELIMITER = '=' * 80 + '\n'

# Builtin field types of the .msg format (rosidl_adapter); anything else names a
# message type.
PRIMITIVE_TYPES = frozenset(
    {
        'bool', 'byte', 'char',
        'float32', 'float64',
        'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64',
        'string', 'wstring',
    }
)


def type_name_of(msg_or_class) -> str:
    """Return the ROS 2 type name ``pkg/msg/Type`` of a generated message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    module = getattr(cls, '__module__', '') or ''
    parts = module.split('.')
    if len(parts) < 2 or parts[1] != 'msg' or not hasattr(cls, '_TYPE_SUPPORT'):
        raise TypeError(f'{cls.__qualname__} is not a generated ROS 2 message class')
    return f'{parts[0]}/msg/{cls.__name__}'


# The message packages whose types a bag may name (ROS 2 common_interfaces and the
# rcl_interfaces ones they use); a schema name is resolved by importing <package>.msg.
MESSAGE_PACKAGES = (
    'builtin_interfaces', 'diagnostic_msgs', 'geometry_msgs', 'nav_msgs', 'rosgraph_msgs',
    'sensor_msgs', 'shape_msgs', 'std_msgs', 'stereo_msgs', 'tf2_msgs', 'trajectory_msgs',
    'visualization_msgs',
)
_TYPE_NAME = re.compile(r'[A-Z][A-Za-z0-9]*')


def split_type_name(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, Type)``; ValueError otherwise."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg' and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise ValueError(f'not a ROS 2 message type name: {type_name!r}')


def message_class(type_name: str):
    """
    Return the generated Python class for ``pkg/msg/Type``.

    rosidl_runtime_py.utilities.get_message does the same; that package is not
    part of the pip ROS wheels, so the class is imported from ``pkg.msg``.
    Only the packages of :data:`MESSAGE_PACKAGES` are imported: a type name
    read from a file never names an arbitrary module. Raises LookupError if
    the package is not one of them, or the package or type is not installed.
    """
    pkg, name = split_type_name(type_name)
    if pkg not in MESSAGE_PACKAGES:
        raise LookupError(f'message package {pkg!r} is not one this package reads '
                          f"({', '.join(MESSAGE_PACKAGES)})")
    if not _TYPE_NAME.fullmatch(name):
        raise LookupError(f'{name!r} is not a message type name')
    try:
        module = importlib.import_module(f'{pkg}.msg')
    except ImportError as exc:
        raise LookupError(f'message package {pkg!r} is not installed') from exc
    cls = getattr(module, name, None)
    if not isinstance(cls, type):
        raise LookupError(f'message type {pkg}/msg/{name} is not installed')
    return cls


def _prefixes(pkg: str) -> list[Path]:
    """Installation prefixes that may hold ``share/<pkg>``, most specific first."""
    prefixes: list[Path] = []
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry:
            prefixes.append(Path(entry))
    spec = importlib.util.find_spec(pkg)
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py
        origin = Path(spec.origin).resolve()
        if len(origin.parents) > 4:
            prefixes.append(origin.parents[4])
    prefixes.append(Path(sys.prefix))
    seen: list[Path] = []
    for prefix in prefixes:
        if prefix not in seen:
            seen.append(prefix)
    return seen


@lru_cache(maxsize=None)
def _interface_file(pkg: str, name: str, ext: str) -> Path | None:
    for prefix in _prefixes(pkg):
        candidate = prefix / 'share' / pkg / 'msg' / f'{name}{ext}'
        if candidate.is_file():
            return candidate
    return None


@lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """Return the installed .msg file of a type, verbatim."""
    pkg, name = split_type_name(type_name)
    path = _interface_file(pkg, name, '.msg')
    if path is None:
        raise AerostateError(
            f'no .msg definition for {pkg}/msg/{name} under share/{pkg}/msg '
            f"(searched {', '.join(str(p) for p in _prefixes(pkg))})"
        )
    with open(path, encoding='utf-8', newline='') as f:
        return f.read()


def msg_dependencies(text: str, package: str) -> set[str]:
    """
    Message types that the fields of one .msg text refer to.

    A type without a package is in ``package``. Names are kept as written
    (``std_msgs/Header``), as rosbag2 does. Constant lines (``uint8 A=1``)
    have builtin types and so add nothing.
    """
    deps: set[str] = set()
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith('#'):
            continue
        token = stripped.split(None, 1)[0]
        base = token.split('[', 1)[0].split('<=', 1)[0]
        if not base or base in PRIMITIVE_TYPES:
            continue
        deps.add(base if '/' in base else f'{package}/{base}')
    return deps


@lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """Return the concatenated definition rosbag2 writes as the MCAP schema data."""
    seen: set[str] = set()
    max_depth = 50  # rosbag2 uses a recursion limit as well

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise AerostateError(f'message definition of {type_name} nests too deeply')
        pkg, _ = split_type_name(name)
        text = msg_text(name)
        out = text
        for dep in sorted(msg_dependencies(text, pkg)):
            if dep not in seen:
                seen.add(dep)
                out += '\n' + DELIMITER + 'MSG: ' + dep + '\n' + append(dep, depth - 1)
        return out

    return append(type_name, max_depth)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """
    Return the REP-2011 type hash (``RIHS01_...``) from the installed .json, or ''.

    rosbag2 Jazzy stores it in the channel metadata as ``topic_type_hash``.
    """
    pkg, name = split_type_name(type_name)
    path = _interface_file(pkg, name, '.json')
    if path is None:
        return ''
    try:
        with open(path, encoding='utf-8') as f:
            hashes = json.load(f).get('type_hashes', [])
    except (OSError, ValueError):
        return ''
    wanted = f'{pkg}/msg/{name}'
    for entry in hashes:
        if isinstance(entry, dict) and entry.get('type_name') == wanted:
            return str(entry.get('hash_string', ''))
    return ''
