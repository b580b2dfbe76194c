"""
The package's configuration files: where they are found and how one is read.

One lookup for every configuration the package names (model configurations,
``estimator.yaml``, a synthesis preset's default): a path that exists is
taken as given; a relative name is looked up in the source tree's
``config/``, then in ``share/aerostate_ros/config`` of the install prefix this
package runs from and of every prefix on ``AMENT_PREFIX_PATH``.
"""

from __future__ import annotations

import os
from pathlib import Path

from aerostate_ros.errors import AerostateError


def config_directories() -> list:
    """Return the existing ``config/`` directories, in the order they are searched."""
    package_dir = Path(__file__).resolve().parent
    candidates = [package_dir.parent / 'config']
    # colcon/pip install: <prefix>/lib/pythonX.Y/site-packages/aerostate_ros
    candidates += [prefix / 'share' / 'aerostate_ros' / 'config'
                   for prefix in package_dir.parents]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / 'aerostate_ros' / 'config')
    return [c for c in candidates if c.is_dir()]


def resolve_config(name) -> Path:
    """
    Return the configuration file ``name`` refers to.

    An existing path as given, else a file of that relative name in the
    first of :func:`config_directories` that holds it; an
    :class:`AerostateError` naming where it looked otherwise.
    """
    path = Path(name)
    if path.is_file():
        return path
    if not path.is_absolute():
        for directory in config_directories():
            if (directory / path).is_file():
                return directory / path
    raise AerostateError(f'{name}: configuration file not found (looked in '
                         f"{', '.join(map(str, config_directories())) or 'no config directory'})")


def display_path(path) -> str:
    """Return ``path`` relative to the configuration directory holding it, else as given."""
    resolved = Path(path).resolve()
    for directory in config_directories():
        try:
            return str(resolved.relative_to(directory.resolve()))
        except ValueError:
            continue
    return str(path)


def read_yaml(path) -> dict:
    """Return the top-level mapping of the YAML file ``path`` (the one loader, ``yaml_files``)."""
    from aerostate_ros.yaml_files import load_file
    return load_file(path, 'configuration')
