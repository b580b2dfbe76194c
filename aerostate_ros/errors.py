"""The one exception type for expected failures.

Anything a user can cause (a bad file, a bad configuration value, a bad flag)
raises :class:`AerostateError` with a one-line message naming what was wrong.
The CLI and the node print that line and exit non-zero; no traceback reaches
the user for an expected failure.
"""


class AerostateError(Exception):
    """An expected failure, reported to the user as a single line."""
