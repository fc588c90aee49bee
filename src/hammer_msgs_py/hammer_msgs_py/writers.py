"""One writer per actuator: who publishes on a command topic, and when that is a conflict.

The valve command has exactly one commanding node, as ros2_control claims a hardware
interface exclusively. The plant (the valve's amplifier) and the controller each poll the
graph for the command topic's publishers; more than one is a conflict, reported with the
writers' names, and the cell stays in its safe state until one is gone (docs/RELIABILITY.md).
A second node of a name already on the graph is refused at start-up
(:func:`hammer_msgs_py.runtime.taken_node_names`). A writer killed outright stays one until
its participant's lease runs out (2 s with the project's Fast DDS profile, docs/DEPLOYMENT.md):
the graph then drops its publisher, and the next poll counts one writer fewer.

Plain Python: the nodes pass in what ``Node.get_publishers_info_by_topic`` returned.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Protocol, Sequence

if TYPE_CHECKING:  # annotations only: the module loads without ROS
    from rclpy.node import Node

# How often a node looks at the graph for a second writer (wall time). Discovery itself
# takes tens of milliseconds over localhost; a query costs about 40 us.
WRITER_CHECK_PERIOD_S = 0.1
# What rmw lists as the node of an endpoint whose node it has not learnt yet: the endpoint
# is discovered before its process's node names are (seen on a busy machine), so a second
# writer can be on the graph, and its commands reach the valve, before anyone can name it.
UNNAMED_NODE = "_NODE_NAME_UNKNOWN_"


@dataclass(frozen=True, order=True)
class Writer:
    node_name: str
    namespace: str

    @property
    def named(self) -> bool:
        return self.node_name != UNNAMED_NODE

    @property
    def full_name(self) -> str:
        if not self.named:
            return "a node not yet named on the graph"
        ns = self.namespace.rstrip("/")
        return f"{ns}/{self.node_name}"


class Endpoint(Protocol):
    """What a writer is read from: rclpy's TopicEndpointInfo, or a test's stand-in."""

    @property
    def node_name(self) -> str: ...

    @property
    def node_namespace(self) -> str: ...


def writers_of(endpoints: Iterable[Endpoint]) -> list[Writer]:
    """Writers from rclpy TopicEndpointInfo-like objects (``node_name``, ``node_namespace``)."""
    return sorted(Writer(e.node_name, e.node_namespace) for e in endpoints)


def intruders(writers: Sequence[Writer], own: Writer | None = None) -> list[Writer]:
    """The writers that make a conflict on a one-writer topic.

    Seen from a subscriber (``own`` None): every writer when there are two or more.
    Seen from the writer ``own``: every other writer (one instance of ``own`` is itself;
    a second node of the same name is an intruder too).
    """
    writers = sorted(writers)
    if own is None:
        return list(writers) if len(writers) > 1 else []
    others = list(writers)
    if own in others:
        others.remove(own)
    return others


def names_text(writers: Sequence[Writer]) -> str:
    return ", ".join(w.full_name for w in writers) or "none"


class WriterWatch:
    """The conflict state of one topic, updated from successive polls; counts each new conflict."""

    def __init__(self, topic: str, own: Writer | None = None) -> None:
        self.topic = topic
        self.own = own
        self.intruders: list[Writer] = []
        self.writers: list[Writer] = []
        self.conflicts = 0  # conflicts begun
        # True after a poll in which a conflict's writers got their names (the begin's
        # report could not name them yet): time to report the conflict again, named.
        self.named_now = False

    @property
    def conflict(self) -> bool:
        return bool(self.intruders)

    def update(self, writers: Sequence[Writer]) -> bool | None:
        """Take a poll; True when a conflict begins, False when it ends, None if unchanged."""
        was = self.conflict
        unnamed_before = any(not w.named for w in self.writers)
        self.writers = sorted(writers)
        self.intruders = intruders(self.writers, self.own)
        self.named_now = was and self.conflict and unnamed_before and all(w.named for w in self.writers)
        if self.conflict and not was:
            self.conflicts += 1
            return True
        if was and not self.conflict:
            return False
        return None

    def reason(self) -> str:
        if not self.conflict:
            return f"one writer on {self.topic}: {names_text(self.writers)}"
        who = "second writer" if self.own is not None else "writers"
        names = names_text(self.intruders)
        if self.own is not None and self.own in self.intruders:
            names += " (a second node of this one's name)"
        return (f"{len(self.writers)} nodes publish on {self.topic} ({who}: "
                f"{names}): safe state until one is gone")


def poll_writers(node: Node, topic: str) -> list[Writer]:
    """The publishers of ``topic`` as ``node`` sees the graph."""
    return writers_of(node.get_publishers_info_by_topic(topic))


# The reference topic may have several writers (the planner, the handle, an HMI), but only
# one may command the ram at a time: the manual one. A planner program ends at the first
# reference from another node, and a new program is refused until the topic has been quiet
# of others for this long (docs/RELIABILITY.md, "Who writes the reference").
REFERENCE_YIELD_S = 1.0


class OwnPayloads:
    """The serialized messages a node sent itself, to tell them from other writers' when its
    own subscription on the same topic hands them back (DDS delivers a node's own messages)."""

    def __init__(self, keep: int = 32) -> None:
        self._sent: deque[bytes] = deque(maxlen=keep)

    def sent(self, raw: bytes) -> bytes:
        self._sent.append(bytes(raw))
        return raw

    def is_own(self, raw: bytes) -> bool:
        raw = bytes(raw)
        if raw in self._sent:
            self._sent.remove(raw)
            return True
        return False


class ForeignWriterWatch:
    """When another writer last published on a topic this node writes (monotonic seconds)."""

    def __init__(self, yield_s: float = REFERENCE_YIELD_S) -> None:
        self.yield_s = float(yield_s)
        self.last_foreign_s: float | None = None
        self.foreign_messages = 0

    def foreign(self, now_s: float) -> None:
        self.last_foreign_s = now_s
        self.foreign_messages += 1

    def busy_for_s(self, now_s: float) -> float:
        """How much longer the topic belongs to the other writer (0 when it is free)."""
        if self.last_foreign_s is None:
            return 0.0
        return max(0.0, self.last_foreign_s + self.yield_s - now_s)
