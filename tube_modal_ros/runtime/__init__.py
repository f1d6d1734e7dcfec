"""Middleware layer: ROS 2 interfaces, the Cyclone DDS runtime and the rclpy runtime.

Node code imports :mod:`tube_modal_ros.runtime.api`, which gives one set of names (``Node``,
``init``, executors, QoS, callback groups, parameter descriptors) from whichever runtime
:func:`tube_modal_ros.runtime.selection.runtime_name` picks.
"""
