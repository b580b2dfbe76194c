"""
Write every output of a run through one mechanism: private temporaries, committed together.

An :class:`OutputSet` holds the outputs of one run. Each output is written
to a temporary file of its own (``mkstemp``: a name no other run uses) in
the target's directory, so the final rename is atomic on one file system.
When the run succeeds, every output is renamed onto its target together; when
it fails or is interrupted (Ctrl-C included, also during the renames),
every temporary is removed and every target keeps what it held before. A
reader never sees a half-written file under a final name, and two runs
writing the same target each write a complete file (the last rename wins).

Every output is checked by :func:`check_output`: it must not be, or link
to (symbolic or hard link: same device and inode, or the same resolved
path), one of the run's inputs, and an existing target must be a regular
file (a directory, a character device or a fifo is never replaced). The
inputs are those the command line names plus every file read through the
package's readers while the run is active (:func:`note_input`).

:func:`atomic_path` is what the writers use: inside an active run it
yields that run's temporary for the path and leaves the commit to the run;
outside one it is a run of a single output.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from pathlib import Path
import secrets
import signal
import stat
import tempfile

from aerostate_ros.errors import AerostateError
from aerostate_ros.interrupts import interrupts_held

_ACTIVE: contextvars.ContextVar = contextvars.ContextVar('aerostate_output_set', default=None)

_KINDS = (
    (stat.S_ISDIR, 'a directory'),
    (stat.S_ISCHR, 'a character device'),
    (stat.S_ISBLK, 'a block device'),
    (stat.S_ISFIFO, 'a fifo'),
    (stat.S_ISSOCK, 'a socket'),
)


def _stat(path: Path):
    """Return ``os.stat(path)`` (links followed), None if there is nothing there."""
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise AerostateError(f'{path}: cannot write: {exc.strerror or exc}') from None


def _resolved(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError):
        return path.absolute()


def _same_file(path: Path, other: Path) -> bool:
    """Tell whether ``path`` and ``other`` name one file: one inode, or one resolved path."""
    try:
        if os.path.samefile(path, other):
            return True
    except (OSError, ValueError):
        pass
    return _resolved(path) == _resolved(other)


def check_output(path, inputs=()) -> None:
    """
    Refuse an output ``path`` that is, or links to, one of ``inputs``, or is not a regular file.

    Raises AerostateError naming the path; a target that does not exist yet is fine.
    """
    path = Path(path)
    found = _stat(path)
    if found is not None and not stat.S_ISREG(found.st_mode):
        kind = next((name for test, name in _KINDS if test(found.st_mode)), 'not a regular file')
        raise AerostateError(f'refusing to write {path}: it is {kind}, not a regular file')
    for given in inputs:
        if given is not None and _same_file(path, Path(given)):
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
    """Return the mode open() would leave ``path`` with: its own, else 0666 less the umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _remove(path) -> None:
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        os.unlink(path)


def _backup(path: Path) -> Path | None:
    """Link the file at ``path`` to a private name (a hard link); None if there is none."""
    if not path.is_file():
        return None
    for _ in range(100):
        name = path.parent / f'.{path.name}.{secrets.token_hex(4)}.old'
        try:
            os.link(path, name)
            return name
        except FileExistsError:
            continue
        except OSError:
            return None         # no hard links here: that target cannot be restored
    return None


class _Output:
    __slots__ = ('path', 'temporary', 'written')

    def __init__(self, path: Path, temporary: Path):
        self.path, self.temporary, self.written = path, temporary, False


class OutputSet:
    """
    The outputs of one run, written under private names and committed together, or not at all.

    ``OutputSet(inputs)`` as a context manager is the active run of this
    thread: :func:`atomic_path`, :class:`~aerostate_ros.bag.BagWriter` and
    :func:`note_input` join it. Leaving the block normally commits
    (:meth:`commit`), leaving it by an exception discards (:meth:`discard`).
    """

    def __init__(self, inputs=()):
        self._inputs: list[Path] = []
        self._outputs: list[_Output] = []
        self._token = None
        for path in inputs:
            if path is not None:
                self.add_input(path)

    # -- registering --------------------------------------------------------
    def add_input(self, path) -> None:
        """Note a file the run reads; AerostateError if it is one of the outputs."""
        path = Path(path)
        for output in self._outputs:
            if _same_file(output.path, path):
                raise AerostateError(f'refusing to write {output.path}: it is the input file '
                                     f'{path}')
        self._inputs.append(path)

    def _find(self, path: Path) -> _Output | None:
        for output in self._outputs:
            if output.path == path or _same_file(output.path, path):
                return output
        return None

    def add(self, path) -> Path:
        """
        Check the output ``path`` and return its temporary (the same one when added again).

        AerostateError when :func:`check_output` refuses it, its directory does
        not exist or cannot be written.
        """
        path = Path(path)
        known = self._find(path)
        if known is not None:
            return known.temporary
        check_output(path, self._inputs)
        if not path.parent.is_dir():
            raise AerostateError(f'{path}: cannot create: directory {path.parent} does not exist')
        try:
            handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.',
                                                 suffix='.partial' + path.suffix)
        except OSError as exc:
            raise AerostateError(f'{path}: cannot write: {exc.strerror or exc}') from None
        os.close(handle)
        self._outputs.append(_Output(path, Path(temporary)))
        return Path(temporary)

    def written(self, path) -> None:
        """Mark the output ``path`` complete: :meth:`commit` renames it onto its target."""
        output = self._find(Path(path))
        if output is None:
            raise KeyError(f'{path} is not an output of this run')
        output.written = True

    def drop(self, path) -> None:
        """Forget the output ``path``: its temporary is removed, its target left as it was."""
        output = self._find(Path(path))
        if output is not None:
            _remove(output.temporary)
            self._outputs.remove(output)

    def has(self, path) -> bool:
        """Tell whether ``path`` is already an output of this run."""
        return self._find(Path(path)) is not None

    # -- finishing ----------------------------------------------------------
    def discard(self) -> None:
        """Remove every temporary; every target keeps what it held."""
        for output in self._outputs:
            _remove(output.temporary)
        self._outputs = []

    def commit(self) -> None:
        """
        Rename every written output onto its target, all of them or none.

        Outputs never marked written are dropped. The targets are checked again
        (something may have appeared there meanwhile); a failed rename or a
        Ctrl-C during the renames puts back what the targets held (a target
        replaced on a file system without hard links cannot be put back).
        """
        try:
            done = [output for output in self._outputs if output.written]
            for output in self._outputs:
                if not output.written:
                    _remove(output.temporary)
            for output in done:
                check_output(output.path, self._inputs)
                # mkstemp makes the file private (0600); the output gets open()'s mode
                os.chmod(output.temporary, _mode_for(output.path))
            with interrupts_held() as (caught, previous):
                self._rename_all(done, caught)
            if caught and callable(previous):
                previous(signal.SIGINT, None)
            elif caught and previous == signal.SIG_DFL:
                raise KeyboardInterrupt
        except OSError as exc:
            raise AerostateError(f'cannot write {exc.filename or "the outputs"}: '
                                 f'{exc.strerror or exc}') from None
        finally:
            self.discard()

    @staticmethod
    def _rename_all(outputs: list[_Output], caught: list) -> None:
        renamed: list[tuple[_Output, Path | None]] = []
        backups = []
        try:
            for output in outputs:
                backup = _backup(output.path)
                backups.append(backup)
                os.replace(output.temporary, output.path)
                renamed.append((output, backup))
            if caught:
                raise KeyboardInterrupt
            _fsync_directories({output.path.parent for output in outputs})
        except BaseException:
            for output, backup in reversed(renamed):
                if backup is not None:
                    os.replace(backup, output.path)
                else:
                    _remove(output.path)
            if caught:
                return          # the interrupt is delivered once the handler is back
            raise
        finally:
            for backup in backups:
                if backup is not None:
                    _remove(backup)

    # -- the active run -----------------------------------------------------
    def __enter__(self) -> 'OutputSet':
        self._token = _ACTIVE.set(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        _ACTIVE.reset(self._token)
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False


def _fsync_directories(directories) -> None:
    """Make the renames durable (best effort: not every platform can fsync a directory)."""
    for directory in directories:
        try:
            fd = os.open(directory, os.O_RDONLY)
        except OSError:
            continue
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)


def active() -> OutputSet | None:
    """Return the run whose outputs are being written in this context, if any."""
    return _ACTIVE.get()


def note_input(path) -> None:
    """Protect ``path`` as an input of the active run (nothing outside one)."""
    run = _ACTIVE.get()
    if run is not None:
        run.add_input(path)


@contextlib.contextmanager
def atomic_path(path, protect=()):
    """
    Yield the temporary path to write the output ``path`` to.

    Inside an active :class:`OutputSet` the temporary is that run's and the
    commit is the run's; outside one the output is committed when the block
    ends normally, and discarded when it ends by an exception. ``protect``:
    input files ``path`` must not be (:func:`check_output`).
    """
    run = _ACTIVE.get()
    if run is None:
        with OutputSet(protect) as own:
            temporary = own.add(path)
            yield temporary
            own.written(path)
        return
    for given in protect:
        if given is not None:
            run.add_input(given)
    temporary = run.add(path)
    try:
        yield temporary
    except BaseException:
        run.drop(path)
        raise
    run.written(path)


def write_csv(path, columns: dict, comment: str | None = None):
    """
    Write equally long columns (name → sequence of numbers) as CSV with a header row.

    ``comment``, if given, goes before it as ``#`` lines.
    """
    write_csv_chunks(path, [columns], comment=comment)


# 12 significant digits: every figure of the outputs, far below their noise, in short rows.
CSV_FORMAT = '%.12g'


def write_csv_chunks(path, chunks, comment: str | None = None, formats=None):
    """
    Write :func:`write_csv`'s file from consecutive chunks of rows, a chunk at a time.

    ``chunks``: an iterable of dicts name → sequence, each with the names of the first.
    ``formats``: name → printf format of the columns not written with :data:`CSV_FORMAT`
    (times of day need their nanoseconds: ``'%.9f'``).
    """
    import numpy as np      # here, not at import: the command line starts without numpy

    names = None
    formats = {} if formats is None else formats
    with atomic_path(path) as temporary:
        with open(temporary, 'w', encoding='utf-8') as handle:
            if comment:
                handle.writelines(f'# {line}\n' for line in comment.splitlines())
            for columns in chunks:
                header = names is None
                names = list(columns) if header else names
                data = np.column_stack([np.asarray(columns[name], dtype=float)
                                        for name in names])
                np.savetxt(handle, data, delimiter=',', header=','.join(names) if header else '',
                           comments='', fmt=[formats.get(name, CSV_FORMAT) for name in names])


__all__ = ['OutputSet', 'active', 'atomic_path', 'check_output',
           'note_input', 'write_csv', 'write_csv_chunks']
