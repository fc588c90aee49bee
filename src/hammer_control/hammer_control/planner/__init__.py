"""Blow-energy planner: from pass and energy requests to ram trajectories.

The modules here are a ROS-free core (energy model, calibration, trajectories, programs,
blow detection, learning) and one thin node (``planner_node``) that wires them to ROS.
"""
