"""``cell --realtime``: the whole graph in one process against the wall clock, until Ctrl-C."""
from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException

from hammer_msgs_py.runtime import close_nodes, init_ros, make_executor, spin_until_shutdown

from .experiments import ControllerSetup
from .runner import build_graph

STRIKE_SERVO_LIMIT_M = 0.028

HOW_TO_DRIVE = """\
cell (realtime): plant_sim, sensor_driver, controller ({mode}), planner, recorder={bag} running.
The controller starts disarmed (valve at its safe state: the ram rises to the top stop).
From another terminal (. install/setup.sh first):
  install/hammer_control/lib/hammer_control/cellctl arm          # then estop / reset / disarm
  install/hammer_control/lib/hammer_control/cellctl strike       # run the planner's blow program
  install/hammer_sensors/lib/hammer_sensors/handle_teleop --ros-args -p mode:=keyboard
  install/hammer_sensors/lib/hammer_sensors/record -o my_run
On a full ROS 2 install: ros2 service call /hammer/controller/arm std_srvs/srv/SetBool "{{data: true}}"
Ctrl-C stops the cell."""


def run_realtime(argv, *, sample_rate_hz: float = 250.0, mode: str = "fuzzy_pid",
                 bag_path=None) -> int:
    stop = init_ros(list(argv))
    executor = make_executor()
    nodes = []
    try:
        # A strike needs the full pilot stroke; the tracking experiments keep the narrower
        # default limit (docs/CONTROL.md, docs/PLANNER.md).
        setup = ControllerSetup(mode, mode, {"servo_setpoint_limit_m": STRIKE_SERVO_LIMIT_M})
        nodes = build_graph(None, setup, initial_ram_height_m=1.0,
                            plant_mode="realtime", sample_rate_hz=sample_rate_hz,
                            bag_path=bag_path, workpiece_height_m=0.18)
        for node in nodes:
            executor.add_node(node)
        print(HOW_TO_DRIVE.format(mode=mode, bag=bag_path or "off"), flush=True)
        spin_until_shutdown(executor, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        close_nodes(executor, nodes)
        rclpy.try_shutdown()
    return 0
