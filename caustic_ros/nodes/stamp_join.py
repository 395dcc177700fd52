"""Items of several streams joined by header stamp, across time jumps back (plain code, no rclpy).

The stereo nodes join each camera's image with its mask (exact stamps) and a rig's left and
right frames (stamps within a slop, as message_filters' approximate-time synchronizer does).
A bag played in a loop or a simulator reset starts its stamps again: the new frames carry
stamps the old ones had, and a join keyed by stamp alone would pair a new left image with an
old right one of the same stamp, or push the new frames out first because their stamps are
the smallest. Here every stream counts its *passes*: a stamp earlier than the stream's
previous one starts the stream's next pass, and items only join items of the same pass. A
pass that no stream is on any more is over: what still waits in it is counted as unmatched
and forgotten. Like message_filters, a stream keeps ``queue_size`` items while they wait;
the oldest is pushed out (and counted) when a newer one finds the queue full.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
from collections.abc import Hashable, Sequence
from typing import Any

from caustic_ros.errors import ConfigError

#: What :meth:`StampJoin.add` says about the item's stamp: in order, the first item of a
#: stream to jump back into a pass no stream was on (a new jump), or one following it there.
IN_ORDER, NEW_JUMP, FOLLOWED_JUMP = "in_order", "new_jump", "followed_jump"


@dataclasses.dataclass(frozen=True)
class Joined:
    """One item of every stream, in the order the streams were given, with their stamps (ns)."""

    stamps_ns: tuple[int, ...]
    items: tuple[Any, ...]


@dataclasses.dataclass(frozen=True)
class AddResult:
    """What one :meth:`StampJoin.add` did.

    Attributes:
        joined: the set the item completed, if any.
        jump: :data:`IN_ORDER`, :data:`NEW_JUMP` or :data:`FOLLOWED_JUMP`.
        previous_stamp_ns: the stream's stamp before this item (None for its first).
        unmatched: per stream, the items this call pushed out or retired unmatched (streams
            with none are left out).
    """

    joined: Joined | None
    jump: str
    previous_stamp_ns: int | None
    unmatched: dict[Hashable, int]

    @property
    def unmatched_total(self) -> int:
        return sum(self.unmatched.values())


class StampJoin:
    """Join items of ``streams`` whose stamps lie within ``slop_s`` of each other, pass by pass.

    Args:
        streams: the stream keys (two or more, distinct); sets list items in this order.
        queue_size: items kept per stream and pass while waiting for partners.
        slop_s: the largest stamp difference within a set, in seconds (0: equal stamps).

    Raises:
        ConfigError: fewer than two streams, a queue size below 1 or a negative slop.
    """

    def __init__(self, streams: Sequence[Hashable], *, queue_size: int, slop_s: float = 0.0) -> None:
        if len(streams) < 2 or len(set(streams)) != len(streams):
            msg = f"a join needs at least two distinct streams, got {list(streams)}"
            raise ConfigError(msg)
        if queue_size < 1:
            msg = f"queue_size must be at least 1, got {queue_size}"
            raise ConfigError(msg)
        if not slop_s >= 0:
            msg = f"slop must be >= 0 s, got {slop_s}"
            raise ConfigError(msg)
        self.streams = tuple(streams)
        self.queue_size = queue_size
        self.slop_ns = int(round(slop_s * 1e9))
        self._pass = dict.fromkeys(self.streams, 0)
        self._last: dict[Hashable, int | None] = dict.fromkeys(self.streams)
        #: pass -> stream -> stamp -> item, in arrival order.
        self._waiting: dict[int, dict[Hashable, dict[int, Any]]] = {0: self._empty()}
        #: Items that never joined a set, per stream: pushed out of a full queue or left in a
        #: pass that ended.
        self.unmatched: collections.Counter[Hashable] = collections.Counter()
        #: Jumps back: passes begun (the first stream to jump back starts one).
        self.jumps = 0

    def _empty(self) -> dict[Hashable, dict[int, Any]]:
        return {stream: {} for stream in self.streams}

    def add(self, stream: Hashable, stamp_ns: int, item: Any) -> AddResult:
        """Offer one item; returns the set it completes, if any, and whether its stamp jumped back.

        An item with the stamp of one already waiting in its stream and pass replaces it
        (counted as unmatched).

        Raises:
            ConfigError: an unknown stream.
        """
        if stream not in self._pass:
            msg = f"unknown stream {stream!r}; streams: {', '.join(map(str, self.streams))}"
            raise ConfigError(msg)
        before = collections.Counter(self.unmatched)
        previous = self._last[stream]
        jump = IN_ORDER
        if previous is not None and stamp_ns < previous:
            jump = self._next_pass(stream)
        self._last[stream] = stamp_ns
        waiting = self._waiting[self._pass[stream]]
        queue = waiting[stream]
        if queue.pop(stamp_ns, None) is not None:
            self.unmatched[stream] += 1
        queue[stamp_ns] = item
        while len(queue) > self.queue_size:
            del queue[next(iter(queue))]
            self.unmatched[stream] += 1
        joined = self._match(waiting, stream, stamp_ns)
        return AddResult(joined=joined, jump=jump, previous_stamp_ns=previous,
                         unmatched=dict(self.unmatched - before))

    def waiting(self, stream: Hashable) -> int:
        """Items of ``stream`` waiting for partners, in every pass."""
        return sum(len(waiting[stream]) for waiting in self._waiting.values())

    def flush(self) -> int:
        """Count every waiting item as unmatched and forget it (the end of the input); returns how many."""
        count = 0
        for waiting in self._waiting.values():
            for stream, queue in waiting.items():
                self.unmatched[stream] += len(queue)
                count += len(queue)
                queue.clear()
        return count

    def _next_pass(self, stream: Hashable) -> str:
        old = self._pass[stream]
        new = old + 1
        self._pass[stream] = new
        jump = FOLLOWED_JUMP
        if new not in self._waiting:
            self._waiting[new] = self._empty()
            self.jumps += 1
            jump = NEW_JUMP
        if old not in self._pass.values():
            for other, queue in self._waiting.pop(old).items():
                self.unmatched[other] += len(queue)
        return jump

    def _match(self, waiting: dict[Hashable, dict[int, Any]], stream: Hashable, stamp_ns: int) -> Joined | None:
        candidates: list[list[int]] = []
        for other in self.streams:
            if other == stream:
                candidates.append([stamp_ns])
                continue
            near = sorted((s for s in waiting[other] if abs(s - stamp_ns) <= self.slop_ns),
                          key=lambda s: abs(s - stamp_ns))
            if not near:
                return None
            candidates.append(near)
        # Closest stamps first; the first combination whose spread fits the slop wins.
        best = min((combo for combo in itertools.product(*candidates) if max(combo) - min(combo) <= self.slop_ns),
                   key=lambda combo: max(combo) - min(combo), default=None)
        if best is None:
            return None
        items = tuple(waiting[key].pop(s) for key, s in zip(self.streams, best))
        return Joined(stamps_ns=tuple(best), items=items)
