"""
The one exception type for expected failures.

Anything a user can cause (a bad file, a bad configuration value, a bad flag)
raises :class:`AerostateError` with a one-line message naming what was wrong.
The CLI and the node print that line and exit non-zero; no traceback reaches
the user for an expected failure.
"""


class AerostateError(Exception):
    """An expected failure, reported to the user as a single line."""


class InvalidInput(AerostateError):
    """
    A sensor message or record that cannot be used, with the reason it is counted under.

    ``reason`` is one of :data:`aerostate_ros.estimation.validation.REASONS`
    (e.g. ``"non_finite"``, ``"unknown_frame"``); the message says what was
    wrong in one line.
    """

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason
