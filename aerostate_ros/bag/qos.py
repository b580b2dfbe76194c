"""
The ``offered_qos_profiles`` channel metadata, as rosbag2 Jazzy writes it.

rosbag2 (``rosbag2_storage::serialize_rclcpp_qos_vector``, metadata version 9)
stores a YAML list with one entry per offering publisher, dumped by yaml-cpp::

    - history: keep_last
      depth: 10
      reliability: reliable
      durability: volatile
      deadline:
        sec: 0
        nsec: 0
      lifespan:
        sec: 0
        nsec: 0
      liveliness: system_default
      liveliness_lease_duration:
        sec: 0
        nsec: 0
      avoid_ros_namespace_conventions: false

Policies are the rmw short names (``rmw_qos_*_policy_to_str``, the same strings
as rclpy's ``Policy.short_key``); durations are ``{sec, nsec}``, 0/0 meaning
"unspecified" (rmw default). yaml-cpp writes no trailing newline.
"""

from __future__ import annotations

from rclpy.qos import qos_profile_sensor_data, QoSProfile

# rclpy's default publisher profile (rmw_qos_profile_default with depth 10):
# keep_last 10, reliable, volatile.
RELIABLE = QoSProfile(depth=10)
# rmw_qos_profile_sensor_data: keep_last 5, best_effort, volatile.
SENSOR_DATA = qos_profile_sensor_data

PRESETS = {'reliable': RELIABLE, 'sensor_data': SENSOR_DATA}


def resolve(qos) -> QoSProfile:
    """Return a QoSProfile from a profile, a preset name ('reliable', 'sensor_data') or None."""
    if qos is None:
        return RELIABLE
    if isinstance(qos, QoSProfile):
        return qos
    if isinstance(qos, str) and qos in PRESETS:
        return PRESETS[qos]
    raise ValueError(f'unknown QoS {qos!r}: use a rclpy QoSProfile or one of {sorted(PRESETS)}')


def _duration(ns: int, indent: str) -> list[str]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return [f'{indent}  sec: {sec}', f'{indent}  nsec: {nsec}']


def _profile_lines(p: QoSProfile) -> list[str]:
    lines = [
        f'history: {p.history.short_key}',
        f'depth: {int(p.depth)}',
        f'reliability: {p.reliability.short_key}',
        f'durability: {p.durability.short_key}',
        'deadline:',
        *_duration(p.deadline.nanoseconds, ''),
        'lifespan:',
        *_duration(p.lifespan.nanoseconds, ''),
        f'liveliness: {p.liveliness.short_key}',
        'liveliness_lease_duration:',
        *_duration(p.liveliness_lease_duration.nanoseconds, ''),
        'avoid_ros_namespace_conventions: '
        f"{'true' if p.avoid_ros_namespace_conventions else 'false'}",
    ]
    return lines


def offered_qos_profiles_yaml(profiles) -> str:
    """Return the YAML text rosbag2 stores for a list of offered QoS profiles."""
    out: list[str] = []
    for profile in profiles:
        lines = _profile_lines(resolve(profile))
        out.append('- ' + lines[0])
        out.extend('  ' + line for line in lines[1:])
    return '\n'.join(out) if out else '[]'
