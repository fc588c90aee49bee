"""Names and parameters of the bag recorder and player (appended to the contract).

Pause, resume and step are in :class:`.names.Services`; this module adds what the bag
tools need beyond them, and registers their parameter specs.
"""
from __future__ import annotations

from .names import NAMESPACE, Nodes
from .parameters import ParamSpec, register


class BagServices:
    """Services of the recorder and player besides pause/resume/step (std_srvs/Trigger)."""

    RECORDER_SPLIT = f"{NAMESPACE}/recorder/split_bagfile"
    RECORDER_IS_PAUSED = f"{NAMESPACE}/recorder/is_paused"
    PLAYER_TOGGLE = f"{NAMESPACE}/player/toggle_paused"
    PLAYER_IS_PAUSED = f"{NAMESPACE}/player/is_paused"


RECORDER_PARAMS = register(Nodes.RECORDER, (
    ParamSpec("discovery_period_s", 0.5,
              "how often the graph is re-read for topics that appeared late", "s",
              min=0.01, max=60.0, read_only=True),
    ParamSpec("diagnostics_period_s", 1.0, "period of the recorder's /diagnostics report", "s",
              min=0.05, max=60.0, read_only=True),
))

PLAYER_PARAMS = register(Nodes.PLAYER, (
    ParamSpec("rate", 1.0, "playback speed as a multiple of the recorded timing", "",
              min=0.001, max=1000.0),
    ParamSpec("diagnostics_period_s", 1.0, "period of the player's /diagnostics report", "s",
              min=0.05, max=60.0, read_only=True),
))
