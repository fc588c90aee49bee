"""QoS profiles of the cell's topics.

Control-loop topics are reliable: lockstep simulation advances only when each message of
the loop arrives, and on the real cell a lost sample is a missed control period.  The
reference is transient-local so a controller that starts late still gets the latest
trajectory.
"""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

# Per-sample loop data (A/D frames, state, valve command, status, truth).
SAMPLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=50,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# The latest reference trajectory, latched for late joiners.
REFERENCE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Events that must all arrive (one per blow, blow requests).
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# Operator input: only the newest matters.
JOY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# Matches what rclpy's TimeSource subscribes with.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

PROFILES = {
    "sample": SAMPLE_QOS,
    "reference": REFERENCE_QOS,
    "event": EVENT_QOS,
    "joy": JOY_QOS,
    "diagnostics": DIAGNOSTICS_QOS,
    "clock": CLOCK_QOS,
}


def describe(profile: QoSProfile) -> str:
    """One-line human description of a profile, for docs and logs."""
    return (f"{profile.reliability.name.lower()}, {profile.durability.name.lower()}, "
            f"{profile.history.name.lower()} {profile.depth}")
