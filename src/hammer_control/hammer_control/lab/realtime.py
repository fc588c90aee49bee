"""``cell --realtime``: the cell against the wall clock, until Ctrl-C.

Four processes.  This one runs the control path, plant_sim -> control stack (sensor_driver
and controller composed: the state handed over in-process, control_stack.py), on one
executor with nothing else but the cell's own node (below); the planner, the operator's page (hmi) and the records node
(docs/RECORDS.md) run in processes of their own, started and stopped here.  The planner's work on a strike (inverting the energy
model, planning the cycle: tens of milliseconds of Python) would otherwise run in a
callback beside the plant's sample timer, and a late sample trips the controller's watchdog
(docs/ARCHITECTURE.md); the page's server and its JSON are kept off the control path for
the same reason.  ``--no-planner``: no planner here, as on a control box whose planner
runs on the operator's computer (docs/DEPLOYMENT.md).

Ready means ready: the cell logs "ready", and its /diagnostics report ``cell`` says so, only
once every node has what it needs, read off each one's /diagnostics (the controller a fresh
state, the planner a state and the controller's status, the page serving, the records
node reporting: lab/supervision.py).  A planner, page or records process that ends is restarted
after a backoff, counted and reported; the control stack is never restarted: if it stops,
the cell says so at ERROR, with what to do, and ends (docs/DEPLOYMENT.md, "Supervision").
"""
from __future__ import annotations

import os
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from hammer_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticReport, level_of, status_counters
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import Nodes, Topics
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.runtime import (CONTROL_PATH_RT_PRIORITY, apply_cpu_affinity, attach_diagnostics,
                                    close_nodes, enter_realtime, init_ros, make_executor,
                                    name_taken_message, realtime_priority_setting, stop_processes,
                                    taken_node_names)
from hammer_msgs_py.parameters import defaults
from hammer_msgs_py.params_hmi import HMI_PARAMS
from hammer_msgs_py.params_plant_sim import PLANT_SIM_PARAMS

from hammer_control.lab.experiments import ControllerSetup
from hammer_control.lab.runner import CELL_NODE_NAME, build_graph
from hammer_control.lab.supervision import (Child, Supervisor, controller_waiting_for, hmi_waiting_for,
                                            planner_waiting_for, reporting)

PLANNER_MODULE = "hammer_control.planner.planner_node"
HMI_MODULE = "hammer_control.hmi.node"
RECORDS_MODULE = "hammer_control.records.records_node"
CHILD_STOP_TIMEOUT_S = 10.0
# The nodes started in processes of their own (lab/supervision.py: what each needs before
# the cell is ready; restarted when they end).
CHILDREN = (
    Child(Nodes.PLANNER, PLANNER_MODULE, planner_waiting_for),
    Child(Nodes.HMI, HMI_MODULE, hmi_waiting_for),
    Child(Nodes.RECORDS, RECORDS_MODULE, reporting),  # the forging records (docs/RECORDS.md)
)
# The control path, in this process: never restarted by it.
CONTROL_STACK = {Nodes.PLANT_SIM: reporting, Nodes.SENSOR_DRIVER: reporting, Nodes.CONTROLLER: controller_waiting_for}
SUPERVISE_PERIOD_S = 0.1
DIAGNOSTICS_PERIOD_S = 1.0
# The billet the cell forges: plant_sim's own default.
CELL_WORKPIECE_HEIGHT_M = defaults(PLANT_SIM_PARAMS)["initial_workpiece_height_m"]

HOW_TO_DRIVE = """\
cell (realtime): plant_sim and the control stack (sensor_driver + controller, {mode}) in this process; {children}.
The controller starts disarmed (valve at its safe state: the ram rises to the top stop).
{page}From another terminal (. install/setup.sh first):
  install/hammer_control/lib/hammer_control/cellctl arm          # then estop / reset / disarm
  install/hammer_control/lib/hammer_control/cellctl strike       # run the planner's blow program
  install/hammer_sensors/lib/hammer_sensors/handle_teleop --ros-args -p mode:=keyboard
  install/hammer_sensors/lib/hammer_sensors/record -o my_run
On a full ROS 2 install: ros2 service call /hammer/controller/arm std_srvs/srv/SetBool "{{data: true}}"
The cell logs "ready" once every node has what it needs (its /diagnostics report "cell" says so too);
an arm or strike before that waits a couple of seconds, then is refused with the reason.
Ctrl-C stops the cell."""

CONTROL_STACK_STOPPED = """the control stack (plant_sim, sensor_driver, controller) stopped: {error!r}. It is not
restarted: the cell ends, its planner, page and records with it; the valve's amplifier puts the
valve at its safe current once commands stop. Check the press, then start the cell again:
its controller starts disarmed: re-arm deliberately (docs/DEPLOYMENT.md, "Supervision")."""


def ros_arguments(argv) -> list[str]:
    """The ROS arguments of ``argv`` (from the first --ros-args on), for the child processes."""
    argv = list(argv)
    return argv[argv.index("--ros-args"):] if "--ros-args" in argv else []


class CellSupervisor(Node):
    """The cell's own node: reads every node's /diagnostics, says when the cell is ready, and
    restarts the processes off the control path (lab/supervision.py); its report is "cell".
    On the control path's executor: a few reports a second, a look at the processes every
    SUPERVISE_PERIOD_S from the loop (:meth:`supervise`)."""

    def __init__(self, supervisor: Supervisor) -> None:
        super().__init__(CELL_NODE_NAME)
        self.supervisor = supervisor
        self.report = DiagnosticReport(name=f"{CELL_NODE_NAME}: cell --realtime, its processes")
        self._last_s = -1.0
        self.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, self._on_diagnostics,
                                 topic_qos(Topics.DIAGNOSTICS))
        self.publish_diagnostics = attach_diagnostics(self, lambda: [supervisor.fill(self.report)],
                                                      DIAGNOSTICS_PERIOD_S)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for status in msg.status:
            name = status.name.split(":", 1)[0]
            if name != CELL_NODE_NAME:
                self.supervisor.on_report(name, level_of(status), status.message,
                                          status_counters(status), now)

    def supervise(self) -> None:
        now = time.monotonic()
        if now - self._last_s < SUPERVISE_PERIOD_S:
            return
        self._last_s = now
        log = self.get_logger()
        try:
            events = self.supervisor.supervise(now)
        except Exception as err:  # noqa: BLE001 - the control loop keeps running whatever this does
            log.error(f"supervising the cell's processes failed: {err!r}", throttle_duration_sec=10.0)
            return
        for event in events:
            # One call site per severity: rclpy refuses a call site whose severity changes.
            if event.level == OK:
                log.info(event.text)
            elif event.level == WARN:
                log.warning(event.text)
            else:
                log.error(event.text)
        if events:
            self.publish_diagnostics()


def page_url() -> str:
    """Where the hmi serves the page with its default parameters."""
    hmi = defaults(HMI_PARAMS)
    return f"http://{hmi['bind_address']}:{hmi['port']}/"


def names_taken_on_graph() -> list[str]:
    """The cell's control-path node names another node already has (one writer per
    actuator), looked up on a context of its own that is shut down again, so that the
    middleware threads of the cell's context still start after its CPU affinity is set."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        return taken_node_names([Nodes.CONTROLLER, Nodes.PLANT_SIM, Nodes.SENSOR_DRIVER], context=context)
    finally:
        rclpy.try_shutdown(context=context)


def run_realtime(argv, *, sample_rate_hz: float = 250.0, mode: str = "fuzzy_pid",
                 bag_path=None, with_hmi: bool = True, with_planner: bool = True) -> int:
    taken = names_taken_on_graph()
    if taken:
        print(name_taken_message("cell", taken), file=sys.stderr)
        return 3
    left_out = {Nodes.PLANNER} if not with_planner else set()
    left_out |= {Nodes.HMI} if not with_hmi else set()
    # Started before this process takes its CPUs and priority; a restart gives them up itself.
    supervisor = Supervisor([c for c in CHILDREN if c.name not in left_out], CONTROL_STACK,
                            ros_arguments(argv), os.sched_getaffinity(0))
    supervisor.start_all(time.monotonic())
    nodes: list = []
    code = 0
    try:
        try:
            apply_cpu_affinity()
            priority = realtime_priority_setting(CONTROL_PATH_RT_PRIORITY)
        except ValueError as err:
            print(f"cell: {err}", file=sys.stderr)
            return 2
        try:
            stop = init_ros(list(argv))
        except ContractError as err:
            print(f"cell: refused arguments: {err}", file=sys.stderr)
            return 2
        executor = make_executor()
        try:
            nodes = build_graph(None, ControllerSetup(mode, mode), initial_ram_height_m=1.0,
                                plant_mode="realtime", sample_rate_hz=sample_rate_hz,
                                bag_path=bag_path, workpiece_height_m=CELL_WORKPIECE_HEIGHT_M,
                                with_planner=False, composed=True)
            cell = CellSupervisor(supervisor)
            nodes.append(cell)
            for node in nodes:
                executor.add_node(node)
            logger = nodes[0].get_logger()
            if not enter_realtime(priority) and priority > 0:
                logger.warning(f"SCHED_FIFO priority {priority} not permitted here: "
                               "normal scheduling (run as root or with CAP_SYS_NICE)")
            page = (f"The operator's page (hmi): {page_url()} unless its -p port:=N says otherwise.\n"
                    if with_hmi else "")
            where = [f"{p.child.name} in process {p.pid}" for p in supervisor.processes]
            if not with_planner:
                where.append("no planner here (--no-planner: start it on the operator's computer)")
            print(HOW_TO_DRIVE.format(mode=mode, page=page, children="; ".join(where) or "nothing else"),
                  flush=True)
            while rclpy.ok() and not stop.requested:
                try:
                    executor.spin_once(timeout_sec=SUPERVISE_PERIOD_S)
                except (KeyboardInterrupt, ExternalShutdownException):
                    raise
                except Exception as err:  # noqa: BLE001 - reported, never restarted (module doc)
                    supervisor.stopped = f"control stack stopped: {err!r}: not restarted"
                    cell.get_logger().error(CONTROL_STACK_STOPPED.format(error=err))
                    cell.publish_diagnostics()
                    code = 1
                    break
                cell.supervise()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            close_nodes(executor, nodes)
            rclpy.try_shutdown()
    finally:
        stop_processes(supervisor.stop_all(), timeout_s=CHILD_STOP_TIMEOUT_S)
    return code
