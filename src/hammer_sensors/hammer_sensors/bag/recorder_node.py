"""BagRecorder: records topics into a rosbag2 bag; embeddable in any executor.

The node only wires the core: :mod:`.selection` decides which topics, :mod:`.qos` how to
subscribe and what to write as offered QoS, :mod:`.storage` writes the bag.  Each
subscription is raw (the CDR bytes as they arrived), and its callback hands the bytes
and the node clock's time (sim time with ``use_sim_time``) straight to the writer.

``close()`` finishes the bag and writes ``metadata.yaml`` with per-topic counts; it runs
however the node ends: explicitly, from ``destroy_node()``, or when its context shuts
down (SIGINT/SIGTERM in an executable).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger

from hammer_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticReport
from hammer_msgs_py.names import Nodes, Services
from hammer_msgs_py.names_bag import BagServices
from hammer_msgs_py.params_recorder import RECORDER_PARAMS
from hammer_msgs_py.parameters import declare
from hammer_msgs_py.runtime import attach_diagnostics

from .lifecycle import ClosesOnShutdown, PauseServices
from .errors import BagError
from .logs import log_lines
from .msgtypes import definition, message_class
from .qos import QosSpec, subscription_qos
from .rosqos import profile_from_spec, spec_from_profile
from .selection import TopicSelection, choose_new_topics
from .storage import BagSummary, BagWriter, StorageOptions


def format_counts(summary: BagSummary) -> list[str]:
    """Summary lines logged when a recording ends."""
    lines = [f"bag {summary.path}: {summary.message_count} messages on "
             f"{len(summary.counts)} topics in {len(summary.files)} file(s)"]
    width = max((len(t) for t in summary.counts), default=0)
    lines += [f"  {topic:<{width}}  {count}" for topic, count in sorted(summary.counts.items())]
    return lines


class BagRecorder(ClosesOnShutdown, PauseServices, Node):
    """Records the selected topics into a bag at ``output``."""

    RUNNING_WORD = "recording"

    def __init__(self, output: str | Path, selection: TopicSelection | None = None,
                 options: StorageOptions | None = None, *,
                 qos_overrides: Mapping[str, QosSpec] | None = None,
                 start_paused: bool = False, node_name: str = Nodes.RECORDER,
                 context=None, parameter_overrides=None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self._closed = False
        self._writer: BagWriter | None = None
        self.selection = selection if selection is not None else default_selection()
        self.options = options if options is not None else StorageOptions()
        self._qos_overrides = dict(qos_overrides or {})
        params = declare(self, RECORDER_PARAMS)
        self.paused = bool(start_paused)
        self._recorded_subs: dict[str, object] = {}
        self._skipped: dict[str, str] = {}      # topic -> reason (unknown type, ...)
        self._ambiguous_warned: set[str] = set()
        self._mismatch_warned: set[str] = set()
        self._subscription_qos: dict[str, QosSpec] = {}
        self.report = DiagnosticReport(name=f"{self.get_name()}: bag recorder")
        for counter in ("topics_recorded", "unknown_types", "ambiguous_topics", "qos_mismatches",
                        "write_errors"):
            self.report.counters[counter] = 0

        writer = BagWriter(Path(output), self.options)
        writer.open()  # BagError if the output exists or cannot be created
        self._writer = writer
        try:
            self._start(params)
        except BaseException:
            self.close()  # a bag that was opened is always left readable
            raise

    def _start(self, params) -> None:
        writer = self._writer
        assert writer is not None
        self._clock = self.get_clock()
        self.context.on_shutdown(self._on_context_shutdown)

        self.create_service(Trigger, Services.RECORDER_PAUSE, self._on_pause)
        self.create_service(Trigger, Services.RECORDER_RESUME, self._on_resume)
        self.create_service(Trigger, BagServices.RECORDER_IS_PAUSED, self._on_is_paused)
        self.create_service(Trigger, BagServices.RECORDER_SPLIT, self._on_split)
        # Discovery runs on wall time: with use_sim_time the clock may not move yet.
        self._discovery_timer = self.create_timer(
            params["discovery_period_s"], self.discover, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self._publish_diagnostics = attach_diagnostics(self, self._reports,
                                                       params["diagnostics_period_s"])
        self.get_logger().info(f"recording to {writer.path} ({self.options.storage}"
                               + (f", {self.options.compression}" if self.options.compression else "")
                               + ")" + (" paused" if self.paused else ""))
        self.discover()

    # -- discovery -----------------------------------------------------------------
    @property
    def bag_path(self) -> Path:
        assert self._writer is not None
        return self._writer.path

    @property
    def recorded_topics(self) -> tuple[str, ...]:
        return tuple(self._recorded_subs)

    def discover(self) -> None:
        """Subscribe to every wanted topic now on the graph (runs on a timer too)."""
        if self._closed:
            return
        graph = {name: types for name, types in self.get_topic_names_and_types()}
        choice = choose_new_topics(graph, self.selection,
                                   set(self._recorded_subs) | set(self._skipped))
        for topic, types in choice.ambiguous.items():
            if topic not in self._ambiguous_warned:
                self._ambiguous_warned.add(topic)
                self.report.count("ambiguous_topics")
                self.get_logger().warning(
                    f"not recording {topic} while it is offered with several types: {', '.join(types)}")
        for topic, msgtype in choice.new.items():
            self._subscribe(topic, msgtype)
        self._check_late_publishers()

    def _check_late_publishers(self) -> None:
        """A publisher that appeared after the subscription and that it cannot hear (a
        best-effort offer to a reliable subscription) is reported once and counted."""
        for topic, sub_qos in self._subscription_qos.items():
            if topic in self._mismatch_warned or sub_qos.reliability != "reliable":
                continue
            offered = [spec_from_profile(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
            if any(q.reliability == "best_effort" for q in offered):
                self._mismatch_warned.add(topic)
                self.report.count("qos_mismatches")
                self.get_logger().warning(
                    f"a best-effort publisher on {topic} appeared after the reliable recording "
                    "subscription: its messages are not recorded (set the topic's QoS with "
                    "--qos-profile-overrides-path)")

    def _subscribe(self, topic: str, msgtype: str) -> None:
        assert self._writer is not None
        try:
            cls = message_class(msgtype)
            msgdef, rihs01 = definition(msgtype)
        except BagError as exc:
            self._skipped[topic] = str(exc)
            self.report.count("unknown_types")
            self.get_logger().error(f"not recording {topic}: {exc}")
            return
        offered = tuple(spec_from_profile(info.qos_profile)
                        for info in self.get_publishers_info_by_topic(topic))
        if not offered and topic not in self._qos_overrides:
            return  # seen through a subscriber only: wait for a publisher to adapt the QoS to
        sub_qos = self._qos_overrides.get(topic) or subscription_qos(offered)
        index = self._writer.add_topic(topic, msgtype, msgdef, rihs01, offered)
        self._subscription_qos[topic] = sub_qos
        self._recorded_subs[topic] = self.create_subscription(
            cls, topic, self._make_callback(index), profile_from_spec(sub_qos), raw=True)
        self.report.count("topics_recorded")
        self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _make_callback(self, index: int):
        write = self._writer.write  # type: ignore[union-attr]
        clock = self._clock

        def on_message(data: bytes) -> None:
            if self.paused or self._closed:
                return
            try:
                write(index, clock.now().nanoseconds, data)
            except Exception:
                self.report.count("write_errors")
                raise
        return on_message

    # -- services ------------------------------------------------------------------
    def pause(self) -> None:
        self.paused = True

    def resume(self) -> None:
        self.paused = False

    def _on_is_paused(self, request, response):
        response.success, response.message = self.paused, "paused" if self.paused else "recording"
        return response

    def _on_split(self, request, response):
        if self._closed or self._writer is None:
            response.success, response.message = False, "the bag is closed"
            return response
        self._writer.split()
        response.success, response.message = True, self._writer.files[-1].path
        return response

    # -- diagnostics ---------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        """Messages recorded so far per topic (closed files plus the current one)."""
        if self._writer is None:
            return {}
        return self._writer.counts()

    def _reports(self) -> list[DiagnosticReport]:
        report = self.report
        problems = (report.counters["unknown_types"] + report.counters["ambiguous_topics"]
                    + report.counters["qos_mismatches"])
        if report.counters["write_errors"]:
            report.set(ERROR, "bag write failed")
        elif problems:
            report.set(WARN, f"{problems} topic(s) not recordable")
        else:
            report.set(OK, "paused" if self.paused else "recording")
        report.counters["refused_parameters"] = getattr(self, "parameter_refusals", {}).get("refused", 0)
        report.values["bag"] = str(self._writer.path) if self._writer else ""
        report.values["paused"] = str(self.paused).lower()
        for topic, count in self.counts().items():
            report.values[f"count {topic}"] = str(count)
        return [report]

    # -- end -----------------------------------------------------------------------
    def close(self) -> BagSummary | None:
        """Finish the bag (metadata.yaml with per-topic counts); idempotent."""
        if self._closed:
            return self._summary if hasattr(self, "_summary") else None
        self._closed = True
        writer = self._writer
        if writer is None:
            return None
        summary = writer.close()
        self._summary = summary
        log_lines(self, format_counts(summary), self._ros_logging())
        return summary



def default_selection() -> TopicSelection:
    """Every cell topic the contract lists."""
    from hammer_msgs_py.contract import cell_topics
    return TopicSelection(defaults=cell_topics())
