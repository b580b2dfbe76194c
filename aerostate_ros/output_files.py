"""
Atomic output files: written to a temporary file beside the target, then renamed.

A reader never sees a half-written file, and a failed (or interrupted: the
removal is in a ``finally``) run leaves no partial output: the temporary
file is in the target's directory (so the rename is atomic on one file
system) and is removed on failure. An input file given in ``protect`` is
never overwritten.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import stat
import tempfile

from aerostate_ros.errors import AerostateError
import numpy as np


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_not_input(path, inputs) -> None:
    """Raise AerostateError if the output ``path`` is one of ``inputs`` (also through a link)."""
    path = Path(path)
    for given in inputs:
        if _same_file(path, Path(given)) or path.resolve() == Path(given).resolve():
            raise AerostateError(f'refusing to write {path}: it is the input file {given}')


def _umask() -> int:
    """Return the process's umask, read without changing it where Linux shows it."""
    try:
        with open('/proc/self/status', encoding='ascii') as status:
            for line in status:
                if line.startswith('Umask:'):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)      # elsewhere the only way to read it is to set it
    os.umask(mask)
    return mask


def _mode_for(path: Path) -> int:
    """
    Return the mode a plain open() would leave ``path`` with.

    Its own if it exists, else 0666 less the umask.
    """
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(path, protect=()):
    """
    Yield a temporary path beside ``path``; on success it replaces ``path``.

    ``protect``: input files ``path`` must not be (:func:`check_not_input`).
    """
    path = Path(path)
    check_not_input(path, protect)
    if not path.parent.is_dir():
        raise AerostateError(f'{path}: directory {path.parent} does not exist')
    try:
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.',
                                             suffix='.partial' + path.suffix)
    except OSError as exc:
        raise AerostateError(f'{path}: cannot write: {exc.strerror}') from None
    os.close(handle)
    try:
        yield Path(temporary)
        # mkstemp makes the file private (0600); the output gets the mode open() would give it
        os.chmod(temporary, _mode_for(path))
        os.replace(temporary, path)
    except OSError as exc:
        raise AerostateError(f'{path}: cannot write: {exc.strerror}') from None
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def write_csv(path, columns: dict, comment: str | None = None):
    """
    Write equally long columns (name → sequence of numbers) as CSV with a header row.

    ``comment``, if given, goes before it as ``#`` lines.
    """
    names = list(columns)
    data = np.column_stack([np.asarray(columns[name], dtype=float) for name in names])
    with atomic_path(path) as temporary:
        with open(temporary, 'w', encoding='utf-8') as handle:
            if comment:
                handle.writelines(f'# {line}\n' for line in comment.splitlines())
            np.savetxt(handle, data, delimiter=',', header=','.join(names), comments='',
                       fmt='%.12g')


__all__ = ['atomic_path', 'check_not_input', 'write_csv']
