"""
Ctrl-C (SIGINT) held back for a stretch of code that must not be cut: one helper.

Used where an exception at an arbitrary point would do harm: the renames
that commit a run's outputs, and the imports of a starting executable (a
KeyboardInterrupt raised inside the import machinery can be swallowed,
"Exception ignored in" a module lock's callback, and the program would go
on as if no Ctrl-C had come).
"""

import contextlib
import signal


@contextlib.contextmanager
def interrupts_held():
    """
    Hold back Ctrl-C (SIGINT) for the duration; yield the list of those that came.

    Only the main thread can change a signal handler, and only one set from Python is
    restored; otherwise nothing is held. A SIGINT the process ignores stays ignored.
    """
    caught: list[int] = []
    # a handler from C, or SIGINT ignored (SIG_IGN): left as it is
    if signal.getsignal(signal.SIGINT) in (None, signal.SIG_IGN):
        yield caught, None
        return
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    except ValueError:
        yield caught, None
        return
    try:
        yield caught, previous
    finally:
        signal.signal(signal.SIGINT, previous)


def caused_by_interrupt(exc: BaseException) -> bool:
    """
    Return whether ``exc`` is a Ctrl-C in disguise: raised from a KeyboardInterrupt.

    C extensions report a KeyboardInterrupt that came while their code ran as an error of
    their own: pybind11 as a TypeError, rpyutils (loading rclpy) as an ImportError.
    """
    return isinstance(exc.__cause__, KeyboardInterrupt)


__all__ = ['caused_by_interrupt', 'interrupts_held']
