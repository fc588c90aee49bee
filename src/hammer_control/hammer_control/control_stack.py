"""control_stack: sensor_driver and controller composed in one process on one executor.

The driver hands each state to the controller in-process (``SensorDriverNode(state_sink=)``
-> ``ControllerNode.take_state``): no DDS hop and no serialization between the two on the
loop's critical path, as ros2_control's controller manager runs its hardware interface and
controllers on one loop.  Both still publish their topics (/hammer/state,
/hammer/valve_command, /hammer/controller/status, /diagnostics) for everyone else, under
their usual node names and with their usual parameters.  The plant (or the real A/D and D/A
cards) is another process.

Parameters: ``--ros-args -p NAME:=VALUE`` reaches both nodes (each takes the ones it
declares); ``-p controller:NAME:=VALUE`` or ``-p sensor_driver:NAME:=VALUE`` only that one.
"""
from __future__ import annotations

import sys

from hammer_sensors.driver_node import SensorDriverNode

from hammer_msgs_py.names import Nodes
from hammer_msgs_py.runtime import run_node

from .controller_node import ControllerNode


def compose(*, context=None, driver_overrides=None, controller_overrides=None) -> list:
    """The two nodes, the driver's states handed to the controller: [driver, controller]."""
    controller = ControllerNode(context=context, parameter_overrides=controller_overrides,
                                state_topic=False)
    try:
        driver = SensorDriverNode(context=context, parameter_overrides=driver_overrides,
                                  state_sink=controller.take_state)
    except Exception:
        controller.destroy_node()
        raise
    return [driver, controller]


def main(argv=None) -> int:
    return run_node(lambda args: compose(), prog="control_stack",
                    description="Sensor driver and ram position controller composed in one "
                                "process: A/D frames -> /hammer/state (published) -> valve "
                                "command, the state handed over in-process.",
                    argv=argv, control_path=lambda node: True,
                    unique_name=(Nodes.SENSOR_DRIVER, Nodes.CONTROLLER))


if __name__ == "__main__":
    sys.exit(main())
