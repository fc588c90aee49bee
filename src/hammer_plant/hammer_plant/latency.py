"""Sample-to-command latency of the control loop, as the plant (the valve) sees it.

Each A/D sample published at wall time t_k is answered by the next valve command not yet
matched to an earlier sample; its latency is the arrival time minus t_k.  The deadline of a
sample is one period after it: an answer later than that, or none by the time a newer
sample is a period old, is a deadline miss.  Pure bookkeeping, no ROS.
"""
from __future__ import annotations

from collections import deque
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
    def __init__(self, period_s: float, capacity: int = 1_000_000) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s={period_s!r}: must be > 0")
        self.period_s = period_s
        self._latencies = np.empty(capacity)
        self._count = 0
        self._pending: deque[float] = deque()
        self.samples = 0
        self.deadline_misses = 0

    def sample_published(self, wall_s: float) -> None:
        # Samples still unanswered a period after they were taken have missed their deadline
        # (an answer arriving later is matched to a newer sample).
        while self._pending and wall_s - self._pending[0] > self.period_s:
            self._pending.popleft()
            self.deadline_misses += 1
        self._pending.append(wall_s)
        self.samples += 1

    def command_received(self, wall_s: float) -> None:
        if not self._pending:
            return  # an answer to a sample already counted as missed
        latency = wall_s - self._pending.popleft()
        if latency > self.period_s:
            self.deadline_misses += 1
        if self._count < self._latencies.size:
            self._latencies[self._count] = latency
            self._count += 1

    def unanswered(self) -> None:
        """The oldest pending sample will get no answer (its answer window is over: the
        I/O link knows which sample a command answers): a deadline miss, counted now."""
        if self._pending:
            self._pending.popleft()
            self.deadline_misses += 1

    def summary(self) -> LatencySummary:
        lat_ms = self._latencies[:self._count] * 1e3
        if lat_ms.size == 0:
            nan = float("nan")
            return LatencySummary(self.samples, nan, nan, nan, self.deadline_misses)
        return LatencySummary(self.samples, float(np.percentile(lat_ms, 50)),
                              float(np.percentile(lat_ms, 99)), float(lat_ms.max()),
                              self.deadline_misses)
