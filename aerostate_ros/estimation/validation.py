"""
Sensor input validation: the one place where an input is accepted or rejected, and why.

The node and ``aerostate replay --direct`` feed the estimator through the
same :class:`InputPipeline` (validation, then the
:class:`~aerostate_ros.estimation.ReorderBuffer`, then the
:class:`~aerostate_ros.estimation.FlowStateEstimator`), so both reject the
same inputs for the same reasons and count them alike. Two stages:

* :meth:`InputValidator.convert` -- the message at the records boundary
  (:mod:`aerostate_ros.wire` raises :class:`~aerostate_ros.errors.InvalidInput`):
  an unknown ``frame_id``, a ``control_surfaces`` JointState whose arrays
  differ in length or that lacks a surface, a negative or non-finite
  variance, an IMU field marked absent (``covariance[0] = -1``).
* :meth:`InputValidator.admit` -- the record: non-finite stamp or value
  (:func:`record_problem`, which the estimator also applies to what it is
  given directly), a value beyond the instrument's range, and its stamp
  against the time line: the same as the input's previous one (repeated),
  or more than ``max_stamp_jump_s`` ahead of the newest accepted stamp (far
  in the future). A stamp older than what the reorder window has already
  released is the window's to judge (it can no longer be put in order): the
  pipeline hands it back with :meth:`InputValidator.late`, which counts it
  as ``stamp_backwards``.

A stamp rejection must not lock the estimator out for good when the source
itself changed its time line (its clock was reset, a bag loops, every
sensor resumes after an outage longer than ``max_stamp_jump_s``):
:data:`NEW_TIMELINE_RECORDS` records in a row that are rejected for their
stamps, lie more than ``max_stamp_jump_s`` away from the newest accepted
stamp, yet agree with each other (each input's stamps increasing, all
within ``max_stamp_jump_s`` of each other) are taken as the new time line.
Records only a little late (a link that reorders more than the window)
are dropped, and never move the time line. A time line ahead (the end of an
outage) is simply taken: the estimator bridges gaps itself (staleness,
predict only, the air-data tracker taking the air data again). A time line
behind (a clock reset): the pipeline releases what the reorder window holds
and restarts the estimator, whose time is ahead of the new one; it
re-initialises from the new data. A single input with a bad clock never
gets there: the other inputs' accepted records break the run.

What is *not* rejected here, because it is valid data the estimator must
handle (doc/inputs.md): a low airspeed (predict only), α or β beyond
the model's tables (clamped and flagged), spikes (the innovation gates),
gaps (staleness).
"""

from __future__ import annotations

from collections import Counter
import math

from aerostate_ros import inputs
from aerostate_ros.errors import InvalidInput
from aerostate_ros.estimation.reorder import ReorderBuffer
from aerostate_ros.inputs import Limits, record_problem
from aerostate_ros.wire.cdr import NotCdr
from aerostate_ros.wire.fields import Mounting

# reason -> what it means (doc/inputs.md, /diagnostics, the replay summary)
REASONS = {
    'unknown_frame': 'frame_id neither base_link (FLU), base_link_frd (FRD) nor the '
                     "sensor's own frame of the mounting settings (imu_frame_id, "
                     'air_data_frame_id)',
    'wrong_length': 'control_surfaces: name and position arrays of different lengths',
    'missing_name': 'control_surfaces: the elevator, aileron or rudder joint is missing',
    'bad_covariance': 'a negative or non-finite variance in the message',
    'no_data': 'sensor_msgs/Imu: covariance[0] = -1 on the rates or the specific force',
    'non_finite': 'a NaN or infinite stamp or value',
    'out_of_range': "beyond the instrument's range (gyro_range_deg_s, accel_range_mps2, "
                    'airspeed_range_mps), a negative dynamic pressure, a static pressure '
                    'outside 1-120 kPa, a temperature outside -100..100 deg C, a surface beyond '
                    '90 deg',
    'stamp_repeated': "the same stamp as the input's previous record",
    'stamp_backwards': 'a stamp older than what the reorder window has already released',
    'stamp_future': 'a stamp more than max_stamp_jump_s after the newest accepted one',
    'invalid_stamp': 'a header stamp whose nanosec is 10^9 or more (no builtin_interfaces/Time)',
    'undecodable': "bytes that are not a message of the topic's type: truncated, another "
                   'encapsulation, a string that is not valid UTF-8',
    'callback_error': "an error of the node's own while it handled the message (logged with "
                      'its type; the estimator restarts from the next data)',
}
# Consecutive stamp-rejected but mutually consistent records that start a new time line.
NEW_TIMELINE_RECORDS = 20


class Rejections:
    """Rejected inputs of one input: count per reason, and the last one's text."""

    def __init__(self):
        self.by_reason = Counter()
        self.last = ''

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def add(self, reason: str, text: str) -> None:
        self.by_reason[reason] += 1
        self.last = text


class InputValidator:
    """
    Accepts or rejects each input message/record, counting rejections per input and reason.

    ``mounting``: the :class:`~aerostate_ros.wire.fields.Mounting` of the
    converters, if not the one the settings describe (identification's own
    description).

    ``rejections[input]`` is a :class:`Rejections` (one per input of
    :data:`aerostate_ros.inputs.INPUTS`); ``new_timelines`` counts
    the time-line changes taken (see the module docstring); :meth:`late`
    returns True for a record that starts one behind.
    """

    def __init__(self, settings, mounting=None):
        self.rejections = {name: Rejections() for name in inputs.NAMES}
        self._mounting = mounting
        self.new_timelines = 0
        self.configure(settings)
        self._last = {}                # input -> last accepted stamp
        self._before = None            # the input's previous stamp, while a record is admitted
        self._run_before = 0
        self._newest = -math.inf
        self._run = 0                  # stamp-rejected, mutually consistent records in a row
        self._run_last = {}
        self._run_newest = -math.inf

    def configure(self, settings) -> None:
        """Take new settings (ranges, ``max_stamp_jump_s``, the mounting's frames)."""
        self.settings = settings
        self.limits = Limits(settings)
        self.mounting = (Mounting.from_settings(settings) if self._mounting is None
                         else self._mounting)
        self.max_jump_s = settings.max_stamp_jump_s

    @property
    def total(self) -> int:
        return sum(r.total for r in self.rejections.values())

    def counts(self) -> dict:
        """Return input -> {reason: count} (only reasons that occurred)."""
        return {name: dict(r.by_reason) for name, r in self.rejections.items()}

    def convert(self, entry, msg):
        """
        Return the record of a message of input ``entry``, or None (rejected and counted).

        ``entry``: an :class:`aerostate_ros.inputs.Input`.
        """
        try:
            return entry.from_msg(msg, self.mounting)
        except InvalidInput as exc:
            self.rejections[entry.name].add(exc.reason, str(exc))
            return None

    def convert_cdr(self, entry, data: bytes, deserialize):
        """
        Apply :meth:`convert` to a message's CDR bytes, read straight into the record.

        The reading is ``entry.from_cdr``; bytes in another encoding are first made a message
        by ``deserialize(data)`` (rclpy).
        """
        try:
            return entry.from_cdr(data, self.mounting)
        except InvalidInput as exc:
            self.rejections[entry.name].add(exc.reason, str(exc))
            return None
        except NotCdr:
            pass
        try:
            msg = deserialize(data)
        except Exception as exc:   # rclpy raises several types (RCLError, UnicodeDecodeError)
            self.rejections[entry.name].add(
                'undecodable', f'{entry.name}: {len(data)} bytes that do not deserialize '
                f"({type(exc).__name__}: {' '.join(str(exc).split())[:120]})")
            return None
        return self.convert(entry, msg)

    def admit(self, record) -> bool:
        """Whether ``record`` may go on to the estimator; a rejection is counted."""
        name = inputs.BY_RECORD[type(record)].name
        problem = record_problem(record, self.limits)
        if problem is not None:
            self.rejections[name].add(*problem)
            return False
        t = record.t
        last = self._last.get(name)
        if t == last:
            return self._stamp_rejected(name, t, 'stamp_repeated',
                                        f'{name}: stamp {t:.6f} s repeated')
        if t > self._newest + self.max_jump_s and self._newest > -math.inf:
            return self._stamp_rejected(
                name, t, 'stamp_future', f'{name}: stamp {t:.6f} s more than '
                f'{self.max_jump_s:g} s after the newest {self._newest:.6f} s')
        # kept until late() has had its say on this record
        self._before, self._run_before = last, self._run
        self._last[name] = t
        self._newest = max(self._newest, t)
        self._run = 0
        return True

    def late(self, record) -> bool:
        """
        Count ``record``, admitted but older than what the reorder window had released.

        It is counted as ``stamp_backwards``; True if it starts a new time line (then push it
        again).
        """
        name = inputs.BY_RECORD[type(record)].name
        if self._before is None:
            del self._last[name]
        else:
            self._last[name] = self._before
        self._run = self._run_before
        text = (f'{name}: stamp {record.t:.6f} s older than what the reorder window has '
                f'released')
        if self._newest - record.t <= self.max_jump_s:
            # merely late (a link that reorders more than the window): no clock reset
            self.rejections[name].add('stamp_backwards', text)
            return False
        return self._stamp_rejected(name, record.t, 'stamp_backwards', text)

    def _stamp_rejected(self, name: str, t: float, reason: str, text: str) -> bool:
        """Count a stamp rejection, unless it completes a new time line (True)."""
        if self._extends_run(name, t):
            self._run += 1
        else:
            self._run, self._run_last, self._run_newest = 1, {}, t
        self._run_last[name] = t
        self._run_newest = max(self._run_newest, t)
        if self._run >= NEW_TIMELINE_RECORDS:
            self._last, self._newest = dict(self._run_last), self._run_newest
            self._run = 0
            self.new_timelines += 1
            return True
        self.rejections[name].add(reason, text)
        return False

    def _extends_run(self, name: str, t: float) -> bool:
        return (self._run > 0 and t > self._run_last.get(name, -math.inf)
                and abs(t - self._run_newest) <= self.max_jump_s)


class InputPipeline:
    """
    Validation, reorder window and estimator, as the node and the direct replay run them.

    :meth:`push_message` (a ROS message on an input topic) and :meth:`push`
    (a record) return the estimates produced; :meth:`finish` releases what
    the reorder window still holds (end of the stream).
    """

    def __init__(self, estimator, settings):
        self.estimator = estimator
        self.validator = InputValidator(settings)
        # The IMU steps the estimator: a record stamped ahead of it waits for it, up to
        # max_stamp_jump_s (the furthest ahead a stamp is admitted).
        self.reorder = ReorderBuffer(settings.reorder_window_s,
                                     clock=inputs.BY_NAME['imu'].record,
                                     hold_s=settings.max_stamp_jump_s)

    def configure(self, settings) -> None:
        self.validator.configure(settings)
        self.reorder.hold_s = settings.max_stamp_jump_s

    def push_message(self, entry, msg) -> list:
        record = self.validator.convert(entry, msg)
        return [] if record is None else self.push(record)

    def push(self, record) -> list:
        validator, reorder = self.validator, self.reorder
        if not validator.admit(record):
            return []
        out = []
        dropped = reorder.dropped
        ready = reorder.push(record)
        if reorder.dropped != dropped:               # older than the window has released
            if not validator.late(record):
                return out
            out = self._new_timeline()
            ready = reorder.push(record)
        process = self.estimator.process
        for r in ready:
            out += process(r, checked=True)          # admit() checked it
        return out

    def _new_timeline(self) -> list:
        """Handle a time line behind: release the old one's records, restart the estimator."""
        out = self.finish()
        self.reorder.clear()
        self.estimator.reset()
        return out

    def finish(self) -> list:
        out = []
        for ready in self.reorder.flush():
            out += self.estimator.process(ready, checked=True)
        return out


__all__ = ['InputPipeline', 'InputValidator', 'Limits', 'NEW_TIMELINE_RECORDS', 'REASONS',
           'Rejections', 'record_problem']
