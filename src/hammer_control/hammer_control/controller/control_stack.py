"""control_stack: sensor_driver and controller composed in one process on one executor.

The driver hands each state to the controller in-process (``SensorDriverNode(state_sink=)``
-> ``ControllerNode.take_state``): no DDS hop and no serialization between the two on the
loop's critical path, as ros2_control's controller manager runs its hardware interface and
controllers on one loop.  Both still publish their topics (/hammer/state,
/hammer/valve_command, /hammer/controller/status, /diagnostics) for everyone else, under
their usual node names and with their usual parameters.  The plant (or the real A/D and D/A
cards) is another process.

With ``-p io_link_path:=PATH`` (the same path as plant_sim's) the samples come, and the
commands go, over the I/O link (hammer_msgs_py.io_link) instead of /hammer/adc and the
command topic: one thread runs :class:`LinkLoop`: it blocks on the link for the next sample
(at most one watchdog period), runs the driver and the controller on it, sends the command
on the link first (and yields the CPU, so a card process waiting on the same core reads it
before this one publishes), then publishes the topics (state, status, and the command as
the controller's report), ticks the controller's watchdog and serves the executor once
(``spin_once(timeout_sec=0)``) for services, parameters, diagnostics and the reference.

Parameters: ``--ros-args -p NAME:=VALUE`` reaches both nodes (each takes the ones it
declares); ``-p controller:NAME:=VALUE`` or ``-p sensor_driver:NAME:=VALUE`` only that one.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter

from hammer_sensors.driver_node import SensorDriverNode

from hammer_msgs_py.adapters import AdcFrame
from hammer_msgs_py.diagnostics import DiagnosticReport
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.io_link import (ANSWER, IO_LINK_PATH_PARAM, SAFE_STATE, LinkRefused, LinkSample,
                                    LinkSocket, SampleReceiver, card_address, pack_command,
                                    stack_address)
from hammer_msgs_py.names import Nodes
from hammer_msgs_py.runtime import StopRequest, run_node, spin_until_shutdown

from hammer_control.controller.controller_node import ControllerNode
from hammer_control.controller.fuzzy import prebuild_default_surface


class LinkLoop:
    """The control stack's loop on the I/O link (module docstring): one thread, the
    executor served between samples."""

    def __init__(self, driver: SensorDriverNode, controller: ControllerNode, path: str) -> None:
        self.driver, self.controller = driver, controller
        self.receiver = SampleReceiver()
        try:
            self.socket = LinkSocket(stack_address(path), card_address(path))
        except OSError as err:
            raise ContractError(IO_LINK_PATH_PARAM, path, f"cannot bind: {err}") from None
        self.path = path
        self._answering: int | None = None   # the sample whose command is being computed
        self.frames_skipped = 0             # older samples queued behind a newer one
        self.commands_sent = 0
        controller.command_sink = self._send_command
        driver.link_report = self._report

    def _send_command(self, current_ma: float) -> None:
        if self._answering is not None:
            frame = pack_command(ANSWER, self._answering, current_ma)
        else:   # the controller's safe states without a sample (the watchdog's)
            frame = pack_command(SAFE_STATE, self.receiver.last_sequence or 0, current_ma)
        if self.socket.send(frame):
            self.commands_sent += 1
            # The card first: under SCHED_FIFO on a shared core the card (same priority) would
            # otherwise wait for this loop's publishing to block before it reads its answer.
            os.sched_yield()

    def _newest_sample(self) -> LinkSample | None:
        """The newest valid sample queued on the link (older ones skipped), or None."""
        newest = None
        while (raw := self.socket.recv()) is not None:
            try:
                sample = self.receiver.accept(raw)
            except LinkRefused as err:
                self.driver.refuse_frame(err)
                continue
            if newest is not None:
                self.frames_skipped += 1
            newest = sample
        return newest

    def step(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a sample; answer it. True if one was answered."""
        if not self.socket.wait(timeout_s):
            return False
        sample = self._newest_sample()
        if sample is None:
            return False
        self._answering = sample.sequence
        try:
            self.driver.take_frame(AdcFrame(sample.sample_time_s, sample.sequence,
                                            sample.ram_position_v, sample.servo_position_v))
        finally:
            self._answering = None
        return True

    def run(self, executor: Executor, stop: StopRequest | None = None) -> None:
        context = self.driver.context
        period_s = self.controller.watchdog_period_s
        next_tick_s = time.monotonic() + period_s
        while rclpy.ok(context=context) and not (stop is not None and stop.requested):
            self.step(max(0.0, next_tick_s - time.monotonic()))
            now = time.monotonic()
            if now >= next_tick_s:
                self.controller.watchdog_tick()
                next_tick_s = max(next_tick_s + period_s, now)
            executor.spin_once(timeout_sec=0)

    def _report(self, report: DiagnosticReport) -> None:
        for name, value in self.receiver.counters.items():
            report.counters[f"io_link_{name}"] = value
        report.counters["io_link_frames_skipped"] = self.frames_skipped
        report.counters["io_link_commands_sent"] = self.commands_sent
        report.counters["io_link_send_failures"] = self.socket.send_failures
        report.values["io_link_path"] = self.path
        report.values["io_link_last_refusal"] = self.receiver.last_refusal or "none"
        report.values["io_link_last_send_error"] = self.socket.last_send_error or "none"

    def close(self) -> None:
        self.socket.close()


class StackSensorDriver(SensorDriverNode):
    """The control stack's sensor driver: ``io_link`` is the :class:`LinkLoop` that serves
    its I/O link, None without one."""

    io_link: LinkLoop | None = None


def compose(*, context: Context | None = None, driver_overrides: list[Parameter] | None = None,
            controller_overrides: list[Parameter] | None = None) -> list[Node]:
    """The two nodes, the driver's states handed to the controller: [driver, controller].
    With the driver's ``io_link_path`` set, ``driver.io_link`` is the :class:`LinkLoop`
    that serves it (the controller's watchdog then ticks in that loop), else None."""
    controller = ControllerNode(context=context, parameter_overrides=controller_overrides,
                                state_topic=False)
    driver = None
    try:
        driver = StackSensorDriver(context=context, parameter_overrides=driver_overrides,
                                   state_sink=controller.take_state, io_link=True)
        driver.io_link = None
        if driver.io_link_path:
            driver.io_link = LinkLoop(driver, controller, driver.io_link_path)
            controller.tick_watchdog_from_owner()
    except Exception:
        controller.destroy_node()
        if driver is not None:
            driver.destroy_node()
        raise
    return [driver, controller]


def spin(nodes: list[Node], executor: Executor, stop: StopRequest) -> None:
    link = getattr(nodes[0], "io_link", None)
    if link is None:
        spin_until_shutdown(executor, stop=stop)
        return
    try:
        link.run(executor, stop)
    finally:
        link.close()


def main(argv: Sequence[str] | None = None) -> int:
    prebuild_default_surface()  # while the name check waits on discovery
    return run_node(lambda args: compose(), prog="control_stack",
                    description="Sensor driver and ram position controller composed in one "
                                "process: A/D frames -> /hammer/state (published) -> valve "
                                "command, the state handed over in-process; with "
                                "-p io_link_path:=PATH the frames and commands go over the "
                                "I/O link (a UNIX datagram socket shared with plant_sim) "
                                "instead of DDS, the topics still published.",
                    argv=argv, control_path=lambda node: True,
                    unique_name=(Nodes.SENSOR_DRIVER, Nodes.CONTROLLER), spin=spin)


if __name__ == "__main__":
    sys.exit(main())
