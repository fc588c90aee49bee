"""plant_sim and control_stack on the I/O link, as `ros2 run` starts them: arm, hold, and
the watchdog's trip when the plant (the card) is gone.  Driven through the contract."""
from __future__ import annotations

import tempfile
from pathlib import Path

from sensor_msgs.msg import JointState

from hammer_msgs_py import Nodes, Topics
from hammer_msgs_py.adapters import HammerState
from hammer_msgs_py.qos import SAMPLE_QOS

HOLD_S = 1.0


def test_on_the_io_link_the_cell_arms_holds_and_trips_when_the_plant_dies(processes, client):
    with tempfile.TemporaryDirectory(prefix="iolink") as tmp:   # short: a socket address
        path = str(Path(tmp) / "link")
        # Watchdog at 100 ms, as the other two-process layout's test: under the suite's load
        # on two cores a scheduling pause of 20 ms is not this test's subject.
        processes.ros2_run("hammer_control", "control_stack", "--ros-args", "-p", f"io_link_path:={path}",
                           "-p", "controller:state_timeout_s:=0.1")
        plant = processes.ros2_run("hammer_plant", "plant_sim", "--ros-args", "-p", "mode:=realtime",
                                   "-p", f"io_link_path:={path}")
        states: list[HammerState] = []
        client.node.create_subscription(JointState, Topics.STATE,
                                        lambda raw: states.append(HammerState.from_bytes(raw)), SAMPLE_QOS,
                                        raw=True)
        nodes = (Nodes.PLANT_SIM, Nodes.SENSOR_DRIVER, Nodes.CONTROLLER)
        assert client.wait(lambda: all(n in client.diagnostics for n in nodes), 60.0), list(client.diagnostics)
        # Nothing moves before a person asks: disarmed, the valve gets the safe rule.
        assert client.fresh_counters(Nodes.CONTROLLER)["safety"] != "armed"
        ok, message = client.arm(timeout_s=60.0)
        assert ok, message
        # Every topic is still published: the states (here), and the ram holds where it was.
        assert client.wait(lambda: len(states) > 10, 10.0)
        start = len(states)
        client.wait(lambda: False, HOLD_S)
        held = [s.ram_position_m for s in states[start:]]
        assert len(held) > 10, len(held)
        assert max(held) - min(held) < 0.01, (min(held), max(held))
        controller = client.fresh_counters(Nodes.CONTROLLER)
        assert controller["safety"] == "armed", controller
        driver = client.fresh_counters(Nodes.SENSOR_DRIVER)
        assert int(driver["io_link_frames_accepted"]) > 0, driver
        assert int(driver["io_link_commands_sent"]) > 0, driver
        card = client.fresh_counters(Nodes.PLANT_SIM)
        assert int(card["io_link_frames_accepted"]) > 0, card
        assert card["valve_writers"] == f"/{Nodes.CONTROLLER}", card   # the link's writer, one
        assert card["io_link_refused_unsent"] == "0", card

        plant.kill()   # the card gone: no more samples
        plant.wait()
        assert client.wait(lambda: int(client.counters(Nodes.CONTROLLER).get("watchdog_trips", "0")) >= 1,
                           10.0), client.counters(Nodes.CONTROLLER)
        assert client.fresh_counters(Nodes.CONTROLLER)["safety"] != "armed"
