"""Sample-to-command latency of the control loop, as the plant (the valve) sees it.

For each A/D sample published at wall time t_k, the latency is the time until the first
valve command that arrives after it.  A sample whose command has not arrived when the next
sample is due is a deadline miss.  Pure bookkeeping, no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LatencySummary:
    samples: int
    latency_p50_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    deadline_misses: int

    def as_dict(self) -> dict:
        return {"samples": self.samples, "latency_p50_ms": self.latency_p50_ms,
                "latency_p99_ms": self.latency_p99_ms, "latency_max_ms": self.latency_max_ms,
                "deadline_misses": self.deadline_misses}


class LatencyMonitor:
    def __init__(self, capacity: int = 1_000_000) -> None:
        self._latencies = np.empty(capacity)
        self._count = 0
        self._pending_since: float | None = None
        self.samples = 0
        self.deadline_misses = 0

    def sample_published(self, wall_s: float) -> None:
        if self._pending_since is not None:
            self.deadline_misses += 1  # the previous sample got no command in its period
        self._pending_since = wall_s
        self.samples += 1

    def command_received(self, wall_s: float) -> None:
        if self._pending_since is None:
            return  # a second command for the same sample: not a latency
        if self._count < self._latencies.size:
            self._latencies[self._count] = wall_s - self._pending_since
            self._count += 1
        self._pending_since = None

    def summary(self) -> LatencySummary:
        lat_ms = self._latencies[:self._count] * 1e3
        if lat_ms.size == 0:
            nan = float("nan")
            return LatencySummary(self.samples, nan, nan, nan, self.deadline_misses)
        return LatencySummary(self.samples, float(np.percentile(lat_ms, 50)),
                              float(np.percentile(lat_ms, 99)), float(lat_ms.max()),
                              self.deadline_misses)
