"""The reorder buffer: frames come back from N renderers in any order and leave in index order.

Pure and clock-free (the caller passes `now`), so it is tested without an event loop.
Indices are issued consecutively by the scheduler, each with a deadline: the time after
which waiting for it costs more than skipping it (a configurable number of frame
intervals after it was issued). Output indices are strictly increasing, always: a frame
that arrives after a later one has left is dropped, never shown out of order, and a
missing frame holds back the ones behind it only until its deadline, or until `max_ready` frames wait
behind it (so memory stays bounded whatever the deadlines are).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class ReorderStats:
    released: int = 0
    late: int = 0  # arrived after its slot had been skipped (or twice)
    skipped: int = 0  # never arrived in time: the stream went on without it


@dataclass
class ReorderBuffer:
    next_index: int = 0  # the next index to release
    max_ready: int = 16  # frames held behind a missing one at most: past that, the missing one is skipped
    stats: ReorderStats = field(default_factory=ReorderStats)
    _deadline: dict[int, float] = field(default_factory=dict)  # issued and not yet released or skipped
    _ready: dict[int, Any] = field(default_factory=dict)  # arrived, waiting for the ones before them
    _issued_to: int = 0  # one past the highest index issued

    def __post_init__(self):
        self._issued_to = max(self._issued_to, self.next_index)  # a buffer may start mid-stream

    def expect(self, index: int, deadline: float) -> None:
        """The scheduler issued frame `index`; it must arrive by `deadline` to be shown."""
        if index < self._issued_to:
            raise ValueError(f"index {index} issued twice or out of order (next is {self._issued_to})")
        for i in range(self._issued_to, index):  # indices the scheduler chose not to issue never block
            self._deadline[i] = float("-inf")
        self._deadline[index] = deadline
        self._issued_to = index + 1

    def push(self, index: int, frame: Any, now: float) -> list[tuple[int, Any]]:
        """A frame arrived; returns the frames that can leave now, in order."""
        if index < self.next_index or index not in self._deadline or index in self._ready:
            self.stats.late += 1
        else:
            self._ready[index] = frame
        return self.poll(now)

    def poll(self, now: float) -> list[tuple[int, Any]]:
        """Release what is in order; skip a missing frame whose deadline has passed."""
        out = []
        while self.next_index < self._issued_to:
            i = self.next_index
            if i in self._ready:
                out.append((i, self._ready.pop(i)))
                self.stats.released += 1
            elif now > self._deadline[i] or len(self._ready) > self.max_ready:
                self.stats.skipped += 1
            else:
                break
            del self._deadline[i]
            self.next_index += 1
        return out

    def cancel(self, index: int) -> None:
        """The frame will never come (its renderer died and it is not re-issued): stop waiting for it."""
        if index in self._deadline and index not in self._ready:
            self._deadline[index] = float("-inf")
