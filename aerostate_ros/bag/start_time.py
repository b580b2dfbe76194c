"""
A bag's start: the instant its times are counted from.

Stamps are time of day, seconds since the Unix epoch (a synthesized run's
t = 0 is stamped at the ``start_time_s`` of its ``aerostate`` metadata; a
recording made in flight carries the time it was made). Time windows,
plots and summaries count seconds since the bag's start: the metadata's
``start_time_s`` when the bag has it, else the log time of its first
message (:meth:`aerostate_ros.bag.BagReader.start_time_ns`).

Precision: a float of seconds since the epoch resolves 2^-22 s (0.24 µs)
near 1.7e9 s. :func:`seconds_since_start` subtracts the start's whole
seconds first, which is exact for any stamp within a factor of two of the
start (Sterbenz's lemma), then its fraction: the result carries the float
stamp's own rounding and no more. Integer nanoseconds (log times, header
stamps) are subtracted as integers before they become seconds.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

# The key of the start time in a bag's 'aerostate' metadata record: whole seconds since the epoch.
START_TIME_KEY = 'start_time_s'
NS_PER_S = 1_000_000_000


# builtin_interfaces/Time's seconds are an int32
LARGEST_START_TIME_S = 2 ** 31 - 1


def recorded_start_time_s(metadata: Mapping[str, str]) -> int | None:
    """
    Return the start time a bag's ``aerostate`` metadata records, None without one.

    Raises ValueError, naming the value (cut short), unless it is a whole number
    of seconds a stamp can carry (0 to 2^31 - 1).
    """
    value = metadata.get(START_TIME_KEY)
    if value is None:
        return None
    text = str(value).strip()
    if not (text.isascii() and text.isdigit() and len(text) <= 10
            and int(text) <= LARGEST_START_TIME_S):
        raise ValueError(f'{START_TIME_KEY} {text[:40]!r} is not whole seconds from 0 to '
                         f'{LARGEST_START_TIME_S}')
    return int(text)


def start_time_ns(metadata: Mapping[str, str], first_log_time_ns: int | None) -> int | None:
    """
    Return the bag's start in nanoseconds since the epoch.

    The metadata's ``start_time_s`` when present, else ``first_log_time_ns``
    (None for a bag without messages).
    """
    recorded = recorded_start_time_s(metadata)
    return first_log_time_ns if recorded is None else recorded * NS_PER_S


def seconds_since_start(t, start_ns: int):
    """
    Return float stamps ``t`` (s since the epoch, scalar or array) as seconds since the start.

    ``start_ns``: the start in integer nanoseconds since the epoch (:func:`start_time_ns`).
    """
    whole, fraction_ns = divmod(int(start_ns), NS_PER_S)
    since = (np.asarray(t, dtype=float) - float(whole)) - fraction_ns * 1e-9
    return float(since) if since.ndim == 0 else since


def nanoseconds_to_seconds_since_start(time_ns, start_ns: int):
    """Return integer times ``time_ns`` (ns since the epoch) as seconds since the start."""
    if isinstance(time_ns, int):
        return (time_ns - int(start_ns)) / NS_PER_S
    return (np.asarray(time_ns, dtype=np.int64) - np.int64(start_ns)) / NS_PER_S


__all__ = ['NS_PER_S', 'START_TIME_KEY', 'nanoseconds_to_seconds_since_start',
           'recorded_start_time_s', 'seconds_since_start', 'start_time_ns']
