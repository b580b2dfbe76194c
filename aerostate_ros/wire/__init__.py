"""
The wire: records <-> the serialized and the message forms of the topic contract.

The one layer where a record of :mod:`aerostate_ros.records` meets a ROS
message, ROS-free (rclpy's message classes at most, no DDS):

* :mod:`~aerostate_ros.wire.cdr` -- CDR bytes <-> records (the node's raw
  subscriptions and pre-serialized outputs, both replays, the bag
  writer's canonical CDR);
* :mod:`~aerostate_ros.wire.messages` -- rclpy message objects <-> records
  (synthesis, rclpy's fallback for bytes that are not plain CDR);
* :mod:`~aerostate_ros.wire.fields` -- what both share: stamps, frames
  (:class:`~aerostate_ros.wire.fields.Mounting`), checks and the records
  built from a message's fields.
"""
