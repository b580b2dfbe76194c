"""
Bag I/O: MCAP files laid out as rosbag2 (Jazzy) writes them.

ROS-free core: rclpy.serialization and the generated message classes, no
rclpy.init and no DDS. See :mod:`aerostate_ros.bag.mcap_io` for what matches
rosbag2 and what differs.

* :class:`BagWriter` -- atomic writer (a private temporary renamed on close,
  :mod:`aerostate_ros.output_files`);
* :class:`BagReader` -- validating reader, with a ``salvage`` mode for
  truncated files;
* :func:`full_definition` -- the ``ros2msg`` schema text rosbag2 stores;
* :func:`type_name_of` / :func:`message_class` -- ``pkg/msg/Type`` <-> class;
* :func:`seconds_since_start` -- stamps as seconds since the bag's start
  (:meth:`BagReader.start_time_ns`, :mod:`aerostate_ros.bag.start_time`).
"""

from aerostate_ros.bag.mcap_io import BagReader, BagWriter, METADATA_NAME
from aerostate_ros.bag.msgdefs import full_definition, message_class, type_name_of
from aerostate_ros.bag.qos import offered_qos_profiles_yaml, RELIABLE, SENSOR_DATA
from aerostate_ros.bag.start_time import seconds_since_start, START_TIME_KEY

__all__ = [
    'BagReader',
    'BagWriter',
    'METADATA_NAME',
    'RELIABLE',
    'SENSOR_DATA',
    'START_TIME_KEY',
    'full_definition',
    'message_class',
    'offered_qos_profiles_yaml',
    'seconds_since_start',
    'type_name_of',
]
