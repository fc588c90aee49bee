"""The nodes of the cell built in-process, and targets on every input they take: each
subscription's callback, each parameter through the node's own set_parameters service
handler, each service of the contract.

The targets are derived from what the nodes declare (their subscriptions, services and
the contract's parameter specs), so a new subscription is fuzzed without editing this
module. Callbacks are called directly, without spinning: fast and in a seeded order.
Nodes on simulated time get their /clock from the harness, so nothing depends on the wall
clock. The context has discovery off: nothing leaves this process.
"""
from __future__ import annotations

import random
import tempfile
from pathlib import Path

from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from hammer_msgs_py import contract
from hammer_msgs_py.names import Nodes, Topics
from hammer_msgs_py.parameters import NODE_PARAMETERS
from hammer_msgs_py.runtime import close_node
from hammer_msgs_py.service_wait import answer_now
from hammer_msgs_py.timeconv import s_to_stamp
from hammer_msgs_py.wire import serialize
from hammer_plant.manipulator_node import ManipulatorSimNode
from hammer_plant.plant_node import PlantSimNode
from hammer_sensors.bag.player_node import BagPlayer
from hammer_sensors.bag.recorder_node import BagRecorder
from hammer_sensors.driver_node import SensorDriverNode
from hammer_sensors.teleop_node import HandleTeleopNode

from hammer_control.controller.controller_node import ControllerNode
from hammer_control.lab.fuzz.fuzz_core import ACCEPTED, REFUSED, Defect, Target, Trial
from hammer_control.lab.fuzz.messages import contract_refuses, mutate_message, valid_example
from hammer_control.lab.fuzz.parameter_targets import parameter_value, to_parameter_msg
from hammer_control.lab.fuzz.values import mutate_bytes, weird_string
from hammer_control.planner.planner_node import PlannerNode

SAMPLE_PERIOD_S = 0.004
IGNORED_TOPICS = ("/parameter_events", Topics.CLOCK)  # rclpy's own subscriptions
TIMER_TICK_PROBABILITY = 0.05
RECORDING_NODES = (Nodes.RECORDER,)
CORRUPTED_FILES = "input_*.yaml"  # the file targets' corrupted files (files.py)


def sim_time():
    return [Parameter("use_sim_time", value=True)]


def node_factories(work_dir: Path, bag_path: Path):
    """(name, make(context)) of every node the cell runs, in start-up order."""
    # plant_sim holds a bar (and so listens to the manipulator), as in the draw-out job.
    bar = [Parameter("bar_length_m", value=0.25), Parameter("initial_workpiece_height_m", value=0.0)]
    return (
        (Nodes.PLANT_SIM, lambda ctx: PlantSimNode(context=ctx, parameter_overrides=bar)),
        (Nodes.MANIPULATOR_SIM, lambda ctx: ManipulatorSimNode(context=ctx, parameter_overrides=sim_time())),
        (Nodes.SENSOR_DRIVER, lambda ctx: SensorDriverNode(context=ctx, parameter_overrides=sim_time())),
        (Nodes.CONTROLLER, lambda ctx: ControllerNode(context=ctx, parameter_overrides=sim_time())),
        (Nodes.PLANNER, lambda ctx: PlannerNode(context=ctx, parameter_overrides=sim_time())),
        (Nodes.HANDLE_TELEOP, lambda ctx: HandleTeleopNode(context=ctx, parameter_overrides=sim_time())),
        (Nodes.PLAYER, lambda ctx: BagPlayer(bag_path, autostart=False, context=ctx)),
        (Nodes.RECORDER, lambda ctx: BagRecorder(Path(tempfile.mkdtemp(dir=work_dir)) / "bag", context=ctx)),
    )


def refusal_total(node) -> int | None:
    """The sum of the node's refusal counters as /diagnostics reports them (None: the node
    keeps no refusal counter)."""
    reports = getattr(node, "_reports", None)
    if reports is None:
        return None
    counters = [(k, v) for r in reports() for k, v in r.counters.items() if "refused" in k]
    return sum(v for _, v in counters) if counters else None


class NodeHarness:
    """The in-process nodes, each one's simulated time, and their targets."""

    def __init__(self, context, work_dir: Path, bag_path: Path) -> None:
        self.context = context
        self.work_dir = work_dir
        self.nodes = {}
        for name, make in node_factories(work_dir, bag_path):
            self.nodes[name] = make(context)
        self.now_s = {name: 1.0 for name in self.nodes}  # each node's own simulated time
        self._clock_feeds = {name: self._clock_feed(node) for name, node in self.nodes.items()}

    @staticmethod
    def _clock_feed(node):
        if not node.get_parameter("use_sim_time").value:
            return None
        return next((s.callback for s in node.subscriptions if s.topic_name == Topics.CLOCK), None)

    def advance(self, name: str) -> float:
        """One sample period on in the node's time, given to its clock (if it runs on
        simulated time): every input is one sample after the node's previous one."""
        now_s = self.now_s[name] = self.now_s[name] + SAMPLE_PERIOD_S
        feed = self._clock_feeds.get(name)
        if feed is not None:
            msg = Clock()
            s_to_stamp(now_s, msg.clock)
            feed(msg)
        return now_s

    def close(self) -> None:
        for node in reversed(list(self.nodes.values())):
            try:
                close_node(node)
            except Exception:  # a node left in a fuzzed state must not lose the run's counts
                pass
        self.nodes.clear()

    # ------------------------------------------------------------------ targets
    def targets(self) -> list[Target]:
        out = []
        for name, node in self.nodes.items():
            for sub in node.subscriptions:
                if sub.topic_name not in IGNORED_TOPICS:
                    out.append(self._subscription_target(name, node, sub))
            if NODE_PARAMETERS.get(name):
                out.append(self._parameter_target(name, node))
            services = [s for s in node.services if s.srv_name in _SERVICE_NAMES]
            if services:
                out.append(self._service_target(name, node, services))
        return out

    def tick_timers(self, node) -> None:
        for timer in list(node.timers):
            if not timer.is_canceled():
                timer.callback()

    def _subscription_target(self, name, node, sub) -> Target:
        spec = next((t for t in contract.TOPICS if t.name == sub.topic_name), None)
        adapter = spec.adapter if spec is not None else None
        # The recorder writes the bytes it is given, as rosbag2 does: nothing to refuse.
        counts_refusals = name not in RECORDING_NODES and refusal_total(node) is not None

        def make(rng: random.Random) -> Trial:
            now_s = self.advance(name)
            msg = valid_example(adapter, sub.msg_type, rng, now_s)
            if rng.random() < 0.75:
                mutate_message(rng, msg)
            data = msg
            if sub.raw:
                data = serialize(msg)
                if rng.random() < 0.4:
                    data = mutate_bytes(rng, data)
            tick = rng.random() < TIMER_TICK_PROBABILITY

            def apply() -> str:
                verdict = contract_refuses(adapter, data)
                before = refusal_total(node) if counts_refusals else 0
                sub.callback(data)
                if tick:
                    self.tick_timers(node)
                if not counts_refusals:
                    return ACCEPTED
                if refusal_total(node) > before:
                    return REFUSED
                if verdict:
                    raise Defect(f"the contract refuses this {sub.msg_type.__name__} but {name} "
                                 "counted no refusal")
                return ACCEPTED

            return Trial(apply, lambda: f"{'bytes ' + data.hex() if sub.raw else repr(data)}"
                                        f"{' then timers' if tick else ''}")

        return Target(f"topic:{name}:{sub.topic_name}", make, refuses=counts_refusals)

    def _parameter_target(self, name, node) -> Target:
        specs = NODE_PARAMETERS[name]
        handler = next(s.callback for s in node.services
                       if s.srv_name.endswith("/set_parameters"))

        def make(rng: random.Random) -> Trial:
            spec = rng.choice(specs)
            param_name = spec.name if rng.random() > 0.03 else weird_string(rng, (spec.name,))
            value = parameter_value(rng, spec)
            corrupted = sorted(self.work_dir.glob(CORRUPTED_FILES))
            if spec.name.endswith("_file") and corrupted and rng.random() < 0.5:
                value = str(rng.choice(corrupted))  # read when the node next uses it

            def apply() -> str:
                request = SetParameters.Request(parameters=[to_parameter_msg(param_name, value)])
                result = handler(request, SetParameters.Response()).results[0]
                if result.successful:
                    return ACCEPTED
                if not result.reason.strip():
                    raise Defect(f"{name} refused {param_name}={value!r} without a reason")
                return REFUSED

            return Trial(apply, lambda: f"{name}: set {param_name} = {value!r}")

        return Target(f"parameters:{name}", make)

    def _service_target(self, name, node, services) -> Target:
        def make(rng: random.Random) -> Trial:
            srv = rng.choice(services)
            request = srv.srv_type.Request()
            if hasattr(request, "data"):
                request.data = rng.random() < 0.6
            query = _SERVICE_NAMES[srv.srv_name].does.startswith("success =")

            def apply() -> str:
                self.advance(name)
                # A request that would wait (for a fresh state, say) is answered as its wait
                # running out would answer it: the fuzzer's time does not pass on its own.
                response = answer_now(srv.callback(request, srv.srv_type.Response()))
                if response.success or query:
                    return ACCEPTED
                if not response.message.strip():
                    raise Defect(f"{srv.srv_name} refused without a reason")
                return REFUSED

            return Trial(apply, lambda: f"call {srv.srv_name} {request!r}")

        # The recorder's triggers have nothing to refuse (pause, resume, split always can),
        # and a split closes and opens a bag file (tens of ms): fewer of them.
        return Target(f"services:{name}", make, refuses=name in _REFUSING_SERVICE_NODES,
                      weight=0.25 if name in RECORDING_NODES else 1.0)


_SERVICE_NAMES = {s.name: s for s in contract.SERVICES}
# Nodes whose services refuse depending on the node's state (arm without a fresh state,
# strike while not armed, step while playing).
_REFUSING_SERVICE_NODES = (Nodes.CONTROLLER, Nodes.PLANNER, Nodes.PLAYER)
