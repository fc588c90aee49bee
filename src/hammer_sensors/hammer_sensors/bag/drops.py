"""Counting the messages a recorder never received, from the publisher's sequence numbers.

Every DDS writer numbers its samples 1, 2, 3, ...; the reader sees the number of each
message it takes with its message info.  A message lost anywhere between the publisher
and the recorder's callback (the publisher's history overwritten before delivery, the
recording subscription's queue overflowing while the recorder was behind) leaves a gap.

The executor hands the recorder the first message of a backlog without its info; the
recorder then takes the rest of the backlog itself, with info.  So the tracker is told of
two kinds of message: *tracked* (with its number) and *untracked* (taken by the executor;
it sits just before the next tracked one).  The gap between two tracked numbers, less the
untracked messages between them, is what was lost: exact for a topic with one publisher.
With several publishers the numbers interleave, so the tracker counts nothing there (it
says so: ``counting`` is False).  No rclpy here.
"""
from __future__ import annotations


class SequenceTracker:
    """Lost-message count of one topic."""

    __slots__ = ("last", "untracked", "lost", "writers", "lost_reported")

    def __init__(self) -> None:
        self.last: int | None = None
        self.untracked = 0
        self.lost = 0
        self.writers = 1
        self.lost_reported = 0

    @property
    def counting(self) -> bool:
        return self.writers == 1

    def set_writers(self, count: int) -> None:
        """The topic's publisher count (from the graph); a change starts a new sequence."""
        if count != self.writers:
            self.writers = count
            self.last = None
            self.untracked = 0

    def untracked_message(self) -> None:
        self.untracked += 1

    def tracked(self, sequence: int | None) -> None:
        if sequence is None or self.writers != 1:
            self.untracked = 0
            return
        last = self.last
        if last is not None and sequence > last:
            gap = sequence - last - 1 - self.untracked
            if gap > 0:
                self.lost += gap
        # sequence <= last: the publisher was restarted (numbers start again at 1)
        self.last = sequence
        self.untracked = 0

    def take_new_losses(self) -> int:
        """Losses since the last call (for a warning while recording)."""
        new = self.lost - self.lost_reported
        self.lost_reported = self.lost
        return new
