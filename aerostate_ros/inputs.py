"""
The estimator's inputs: one entry per input, iterated over by every path.

An :class:`Input` says all there is about one input: its name (the key of
its counters, its ``<name>_topic`` and ``<name>_timeout_s`` settings), its
message type, the record it becomes, its converters from CDR bytes
(:mod:`aerostate_ros.wire.cdr`) and from message objects
(:mod:`aerostate_ros.wire.messages`), the check of the record's values against the
instrument ranges, and whether the estimator needs it. The node subscribes
to :data:`INPUTS`, both replays and identification read a bag's topics
through :func:`match_topics` and the converters, validation checks records
with :func:`record_problem`, diagnostics report per entry. A new input is
one entry here and one handler in the estimator.

Topic names follow ROS: a relative name (``imu``) resolves in a namespace
(the root one for a bag: ``imu`` and ``/imu`` are the same topic), and a
remapping ``FROM:=TO`` (``imu:=/fmu/imu``) renames an input's topic as
``--ros-args -r`` does for the node. A bag's other topics are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.settings import FIT_SPAN_STRETCH
from aerostate_ros.records import resolve_name
from aerostate_ros.wire.cdr import (
    air_data_from_cdr,
    controls_from_cdr,
    dynamic_pressure_from_cdr,
    imu_from_cdr,
    static_pressure_from_cdr,
    temperature_from_cdr,
    thrust_from_cdr,
)
from aerostate_ros.wire.messages import (
    air_data_from_msg,
    controls_from_msg,
    dynamic_pressure_from_msg,
    imu_from_msg,
    static_pressure_from_msg,
    temperature_from_msg,
    thrust_from_msg,
)

CONTROL_LIMIT_RAD = math.pi / 2.0


@dataclass(frozen=True)
class Input:
    """One input of the estimator."""

    name: str
    default_topic: str         # the packaged <name>_topic setting
    type_name: str
    record: type
    from_cdr: Callable
    from_msg: Callable
    check: Callable
    required: bool
    description: str

    @property
    def topic_setting(self) -> str:
        return f'{self.name}_topic'

    def topic(self, settings) -> str:
        """Return the input's topic name in the settings (before remapping)."""
        return getattr(settings, self.topic_setting)

    def timeout_s(self, settings) -> float:
        return getattr(settings, f'{self.name}_timeout_s')

    def deserialize(self, data: bytes):
        """
        Return the message of CDR bytes, read by rclpy.

        The fallback for bytes that are not the plain CDR the ``from_cdr``
        converters read (rclpy loads only when it is needed).
        """
        from aerostate_ros.bag import message_class
        from rclpy.serialization import deserialize_message
        return deserialize_message(data, message_class(self.type_name))


class Limits:
    """The instrument ranges of :func:`record_problem`, in SI units, from the settings."""

    def __init__(self, settings):
        self.gyro = math.radians(settings.gyro_range_deg_s)
        self.accel = settings.accel_range_mps2
        self.airspeed = settings.airspeed_range_mps
        # q̄ of the airspeed range at twice sea-level density
        self.pressure = 0.5 * 2.45 * self.airspeed ** 2
        # the thrust of a rocket-assisted take-off is below this many g of a 100 t aircraft
        self.thrust = 1.0e7
        # the ambient pressure from a 30 km flight to a deep mine, outside air -100..+100 °C
        self.static_pressure = (1.0e3, 1.2e5)
        self.temperature = (173.15, 373.15)


def _beyond(values, limit: float) -> bool:
    return abs(values[0]) > limit or abs(values[1]) > limit or abs(values[2]) > limit


def _finite(values) -> bool:
    isfinite = math.isfinite
    return all(isfinite(v) for v in values)


def _imu_problem(record, limits):
    w, f = record.angular_velocity, record.linear_acceleration
    if not _finite((w[0], w[1], w[2], f[0], f[1], f[2])):
        return 'non_finite', f'imu at {record.t:.6f} s: non-finite rate or specific force'
    if _beyond(w, limits.gyro) or _beyond(f, limits.accel):
        return 'out_of_range', f'imu at {record.t:.6f} s: beyond the gyro or accelerometer range'
    return None


def _air_data_problem(record, limits):
    v = record.velocity
    if not _finite((v[0], v[1], v[2])):
        return 'non_finite', f'air_data at {record.t:.6f} s: non-finite velocity'
    if _beyond(v, limits.airspeed):
        return 'out_of_range', f'air_data at {record.t:.6f} s: beyond the airspeed range'
    return None


def _dynamic_pressure_problem(record, limits):
    if not math.isfinite(record.pascal):
        return 'non_finite', f'dynamic_pressure at {record.t:.6f} s: {record.pascal!r} Pa'
    if not 0.0 <= record.pascal <= limits.pressure:
        return 'out_of_range', f'dynamic_pressure at {record.t:.6f} s: {record.pascal:g} Pa'
    return None


def _controls_problem(record, limits):
    positions = (record.elevator, record.aileron, record.rudder)
    if not _finite(positions):
        return 'non_finite', f'control_surfaces at {record.t:.6f} s: non-finite position'
    if _beyond(positions, CONTROL_LIMIT_RAD):
        return 'out_of_range', f'control_surfaces at {record.t:.6f} s: beyond 90 deg'
    return None


def _static_pressure_problem(record, limits):
    if not math.isfinite(record.pascal):
        return 'non_finite', f'static_pressure at {record.t:.6f} s: {record.pascal!r} Pa'
    low, high = limits.static_pressure
    if not low <= record.pascal <= high:
        return 'out_of_range', (f'static_pressure at {record.t:.6f} s: {record.pascal:g} Pa '
                                f'outside [{low:g}, {high:g}] Pa')
    return None


def _temperature_problem(record, limits):
    if not math.isfinite(record.kelvin):
        return 'non_finite', f'temperature at {record.t:.6f} s: {record.kelvin!r} K'
    low, high = limits.temperature
    if not low <= record.kelvin <= high:
        return 'out_of_range', (f'temperature at {record.t:.6f} s: {record.kelvin:g} K '
                                f'outside [{low:g}, {high:g}] K')
    return None


def _thrust_problem(record, limits):
    f, m = record.force, record.moment
    if not _finite((f[0], f[1], f[2], m[0], m[1], m[2])):
        return 'non_finite', f'thrust at {record.t:.6f} s: non-finite force or moment'
    if _beyond(f, limits.thrust) or _beyond(m, limits.thrust):
        return 'out_of_range', f'thrust at {record.t:.6f} s: beyond 1e7 N or N m'
    return None


def _entry(name, topic, record, from_cdr, from_msg, check, required, description) -> Input:
    return Input(name, topic, records.TOPIC_TYPES[topic], record, from_cdr, from_msg, check,
                 required, description)


INPUTS = (
    _entry('air_data', records.TOPIC_AIR_DATA, records.AirData, air_data_from_cdr,
           air_data_from_msg, _air_data_problem, True,
           'air-relative velocity at the air-data head'),
    _entry('dynamic_pressure', records.TOPIC_DYNAMIC_PRESSURE, records.DynamicPressure,
           dynamic_pressure_from_cdr, dynamic_pressure_from_msg,
           _dynamic_pressure_problem, False, 'dynamic pressure at the air-data head'),
    _entry('imu', records.TOPIC_IMU, records.ImuSample, imu_from_cdr,
           imu_from_msg, _imu_problem, True, 'body rates and specific force'),
    _entry('controls', records.TOPIC_CONTROLS, records.Controls, controls_from_cdr,
           controls_from_msg, _controls_problem, False, 'control-surface positions'),
    _entry('thrust', records.TOPIC_THRUST, records.Thrust, thrust_from_cdr,
           thrust_from_msg, _thrust_problem, False,
           'propulsion force and moment at the CG'),
    _entry('static_pressure', records.TOPIC_STATIC_PRESSURE, records.StaticPressure,
           static_pressure_from_cdr, static_pressure_from_msg,
           _static_pressure_problem, False,
           'ambient static pressure (with temperature: the density p/(R T))'),
    _entry('temperature', records.TOPIC_TEMPERATURE, records.AirTemperature,
           temperature_from_cdr, temperature_from_msg, _temperature_problem,
           False, 'outside air temperature (with static pressure: the density p/(R T))'),
)
BY_NAME = {entry.name: entry for entry in INPUTS}
BY_RECORD = {entry.record: entry for entry in INPUTS}
BY_DEFAULT_TOPIC = {entry.default_topic: entry for entry in INPUTS}
NAMES = tuple(BY_NAME)


def record_problem(record, limits: Limits):
    """
    Return (reason, one-line text) of what makes ``record`` unusable, or None.

    Finite stamp and values, each within its instrument range (a NaN fails
    every comparison, so ``not (|v| <= limit)`` catches it too).
    """
    entry = BY_RECORD[type(record)]
    if not math.isfinite(record.t):
        return 'non_finite', f'{entry.name}: stamp {record.t!r}'
    return entry.check(record, limits)


# -- topic names ------------------------------------------------------------------------------

def parse_remaps(texts) -> list:
    """
    Return (from, to) pairs of ``FROM:=TO`` remapping rules, in the ROS spelling.

    Raises AerostateError (one line) for a rule that is not ``FROM:=TO``.
    """
    rules = []
    for text in texts or ():
        source, sep, target = text.partition(':=')
        if not sep or not source.strip() or not target.strip() or ':=' in target:
            raise AerostateError(f'--remap: expected FROM:=TO (e.g. imu:=/fmu/imu), got {text!r}')
        rules.append((resolve_name(source), resolve_name(target)))
    return rules


def input_topics(settings, remaps=(), namespace: str = '/') -> dict:
    """
    Map each input's name to its resolved topic.

    The settings' name, then the first remapping rule that matches it (as
    ROS applies rules).
    """
    out = {}
    for entry in INPUTS:
        topic = resolve_name(entry.topic(settings), namespace)
        for source, target in remaps:
            if source == topic:
                topic = target
                break
        out[entry.name] = topic
    return out


def match_topics(bag_topics: dict, settings, remaps=(), source: str = 'bag',
                 needed=None) -> dict:
    """
    Map a bag's topics to the inputs: {bag topic: :class:`Input`}.

    ``bag_topics``: topic -> type name (``BagReader.topics()``), names
    absolute or relative. Topics no input names are left out (ignored). A
    remapping rule that matches no input's topic, an input topic of another
    type, and a missing input of ``needed`` (names; default: the required
    inputs) are errors, each one line naming ``source``.
    """
    wanted = input_topics(settings, remaps)
    names = {resolve_name(entry.topic(settings)) for entry in INPUTS}
    for rule_source, rule_target in remaps:
        if rule_source not in names:
            raise AerostateError(f'--remap {rule_source}:={rule_target}: {rule_source} is no '
                                 f"input topic (they are {', '.join(sorted(names))})")
    by_resolved = {}
    for topic in bag_topics:
        by_resolved.setdefault(resolve_name(topic), topic)
    needed = {e.name for e in INPUTS if e.required} if needed is None else set(needed)
    out, missing = {}, []
    for entry in INPUTS:
        topic = by_resolved.get(wanted[entry.name])
        if topic is None:
            if entry.name in needed:
                missing.append(f'{entry.name} ({wanted[entry.name]}, {entry.type_name})')
            continue
        if _type_name(bag_topics[topic]) != entry.type_name:
            raise AerostateError(f'{source}: topic {topic} has type {bag_topics[topic]}, '
                                 f'expected {entry.type_name} ({entry.name})')
        out[topic] = entry
    if missing:
        raise AerostateError(f"{source}: no {' and no '.join(missing)} topic; topics in the "
                             f"bag: {', '.join(sorted(bag_topics)) or 'none'} (--remap "
                             f'FROM:=TO renames an input topic)')
    return out


def density_problem(bag_topics: dict, settings, remaps=(), density_set: bool = False,
                    source: str = 'bag'):
    """
    Return the one-line refusal of a bag whose air density nothing gives, or None.

    The density of q̄ = ½ρV² comes from a dynamic-pressure topic (with the
    airspeed), else from static pressure and temperature (p/(R·T)), else
    from ``density_kgpm3``, which must then be set by the parameter file
    (``density_set``): the packaged value (sea level) would be silently
    wrong at altitude.
    """
    present = {entry.name for entry in match_topics(bag_topics, settings, remaps, source,
                                                    needed=()).values()}
    pressure_and_temperature = {'static_pressure', 'temperature'} <= present
    if density_set or 'dynamic_pressure' in present or pressure_and_temperature:
        return None
    wanted = input_topics(settings, remaps)
    return (f"{source}: no {wanted['dynamic_pressure']} topic and no "
            f"{wanted['static_pressure']} and {wanted['temperature']} topics, so nothing "
            'measures the air density of q = 1/2 rho V^2: set density_kgpm3 (kg/m^3, the '
            "flight's) in the parameter file (--params), or --remap the topics")


def rate_of_intervals(intervals):
    """
    Return samples per second of the median of the positive stamp ``intervals``, or None.

    None for fewer than 2 positive intervals. The one measure of an input's
    rate, in the replays (:func:`measured_rates`) and on the node's
    ``/diagnostics``.
    """
    import numpy as np
    steps = np.asarray(intervals, dtype=float)
    steps = steps[steps > 0.0]
    return 1.0 / float(np.median(steps)) if len(steps) >= 2 else None


def measured_rates(records_in) -> dict:
    """
    Return input name -> :func:`rate_of_intervals` of its sorted stamps.

    From a sequence of input records; inputs with fewer than 3 records are left out.
    """
    import numpy as np
    stamps = {}
    for record in records_in:
        stamps.setdefault(BY_RECORD[type(record)].name, []).append(record.t)
    out = {}
    for name, t in stamps.items():
        rate = rate_of_intervals(np.diff(np.sort(np.asarray(t, dtype=float))))
        if rate is not None:
            out[name] = rate
    return out


def rate_problems(rates: dict, settings, topics: dict) -> dict:
    """
    Return input name -> one line on its rate too low for a setting, per input that has one.

    The line names the topic, its measured rate and the setting.

    ``rates``: input name -> measured rate (:func:`rate_of_intervals`);
    ``topics``: input name -> its topic as the line names it. The
    angular-acceleration fit needs ``angular_accel_order + 2`` IMU samples,
    whose span may exceed ``angular_accel_window_s`` by at most
    :data:`~aerostate_ros.estimation.settings.FIT_SPAN_STRETCH` (the fit
    takes that many samples whatever the window holds); each input's
    ``<name>_timeout_s`` must
    not be shorter than its sample interval (every sample would be stale
    before the next). One line per input, the first problem found; inputs
    without a problem are left out.
    """
    problems = {}
    imu = rates.get('imu')
    if imu is not None:
        window, order = settings.angular_accel_window_s, settings.angular_accel_order
        samples = int(math.floor(window * imu + 0.5)) + 1     # as the fit counts them
        if (order + 1) / imu > FIT_SPAN_STRETCH * window:
            problems['imu'] = (f"{topics['imu']} at its measured {imu:.4g} Hz: "
                               f'angular_accel_window_s {window:g} s holds {samples} samples, '
                               f'its order-{order} fit needs {order + 2} '
                               f'(angular_accel_window_s at least {(order + 1) / imu:.3g} s)')
    for entry in INPUTS:
        rate = rates.get(entry.name)
        if rate is None or entry.name in problems:
            continue
        timeout = entry.timeout_s(settings)
        if timeout * rate < 1.0 - 1e-6:
            problems[entry.name] = (
                f'{topics[entry.name]} at its measured {rate:.4g} Hz ({1.0 / rate:.3g} s '
                f'apart): {entry.name}_timeout_s {timeout:g} s is shorter than its interval, '
                'every sample would go stale before the next (set '
                f'{entry.name}_timeout_s above {1.0 / rate:.3g} s)')
    return problems


def rate_problem(rates: dict, settings, remaps=(), source: str = 'bag'):
    """
    Return the one-line refusal of an input rate too low for a setting, or None.

    The first of :func:`rate_problems` (the IMU's window first, then the
    inputs in registry order), its topic after ``remaps``, prefixed with ``source``.
    """
    problems = rate_problems(rates, settings, input_topics(settings, remaps))
    return f'{source}: {next(iter(problems.values()))}' if problems else None


def read_records(reader, validator, remaps=(), source: str = 'bag', others=None,
                 with_inputs: bool = True) -> list:
    """Return the list of :func:`iter_records`."""
    return list(iter_records(reader, validator, remaps, source, others, with_inputs))


def iter_records(reader, validator, remaps=(), source: str = 'bag', others=None,
                 with_inputs: bool = True):
    """
    Yield a bag's input records, in bag order, through the registry's converters.

    ``reader``: an open :class:`~aerostate_ros.bag.BagReader`; the input
    topics are matched by :func:`match_topics` to ``validator.settings``
    (after ``remaps``), each message's CDR bytes converted by
    ``validator.convert_cdr`` (an
    :class:`~aerostate_ros.estimation.validation.InputValidator`, which
    counts what it rejects, as the node counts it). ``others``: bag topic ->
    ``callback(data)`` for other topics read in the same pass (truth).
    ``with_inputs=False`` reads only those.
    """
    matched = match_topics(reader.topics(), validator.settings, remaps, source=source)
    others = others or {}
    wanted = (list(matched) if with_inputs else []) + list(others)
    convert = validator.convert_cdr
    for topic, _, data in reader.messages(topics=wanted, raw=True):
        entry = matched.get(topic)
        if entry is None:
            others[topic](data)
            continue
        record = convert(entry, data, entry.deserialize)
        if record is not None:
            yield record


def _type_name(type_name: str) -> str:
    """``pkg/msg/Type`` of ``pkg/Type`` or ``pkg/msg/Type``."""
    parts = type_name.split('/')
    return f'{parts[0]}/msg/{parts[-1]}' if len(parts) in (2, 3) else type_name


__all__ = ['BY_DEFAULT_TOPIC', 'BY_NAME', 'BY_RECORD', 'INPUTS', 'Input',
           'Limits', 'NAMES', 'density_problem', 'input_topics', 'iter_records', 'match_topics',
           'measured_rates', 'parse_remaps', 'rate_of_intervals', 'rate_problem', 'rate_problems',
           'read_records', 'record_problem', 'resolve_name']
