"""Data acquisition: rosbag2 record, replay and inspection without the rosbag2 tools.

The ROS-free core (topic selection, QoS metadata, splitting, bag storage, playback
timing, info formatting) lives in plain modules; ``recorder_node`` and ``player_node``
wire it to rclpy, and ``record``/``play``/``info`` are the executables.
"""
