"""Frames waiting for a node's workers: a short queue per camera with a latency bound (no rclpy).

Camera drivers deliver frames unevenly: over DDS the repairs of a reliable stream arrive
in bursts, two or three frames at once. A slot that keeps only the newest frame throws
the others of a burst away although the worker has time for them; an unbounded queue lets
latency grow without limit when the worker falls behind. :class:`FrameQueues` keeps up
to ``size`` frames per camera and drops a frame only when it has waited longer than
``max_latency_s`` or when a newer one finds the queue full, and says so, so that the node
can count every loss.

Several workers may take from one :class:`FrameQueues`: with ``exclusive`` a camera whose
frame one worker holds is skipped by the others until :meth:`FrameQueues.release`, so that
each camera's frames are processed one at a time and in order (a video model's history
needs them so, and so do the stamps of what is published), while different cameras are
processed side by side. Queues added with ``first`` (:meth:`FrameQueues.add_queue`) are
served before the others: ``caustic-ros run`` queues the stereo pairs the masks complete
there, so that the same workers finish a pair before they start masking the next frames,
and what cannot be kept up with is dropped before any work went into it.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
from collections.abc import Callable, Hashable, Sequence
from typing import Any

#: Why a frame was dropped: a newer frame found its camera's queue full, or it waited too long.
OVERFLOW, LATE = "overflow", "late"

DropCallback = Callable[[Hashable, str, float], None]


@dataclasses.dataclass(frozen=True)
class QueuedFrame:
    """A frame taken from the queue: its camera, the message and when it was received
    (monotonic seconds)."""

    camera: Hashable
    message: Any
    received_at: float


@dataclasses.dataclass
class _Queue:
    size: int
    max_latency_s: float
    on_drop: DropCallback
    items: collections.deque[tuple[Any, float]] = dataclasses.field(default_factory=collections.deque)


class FrameQueues:
    """One FIFO per camera; :meth:`take` serves the cameras in turn so that none starves.

    Args:
        cameras: the keys of the queues, in serving order.
        size: frames kept per camera (1 keeps only the newest).
        max_latency_s: a frame older than this when its turn comes is dropped.
        on_drop: called as ``on_drop(camera, reason, now)`` for every dropped frame,
            ``reason`` :data:`OVERFLOW` or :data:`LATE` (while the queue's lock is held:
            keep it short).
        exclusive: each camera to one worker at a time: a taken camera is skipped until
            :meth:`release` (for several workers on one set of queues).
    """

    def __init__(self, cameras: Sequence[Hashable], *, size: int, max_latency_s: float,
                 on_drop: DropCallback | None = None, exclusive: bool = False) -> None:
        _check_size(size)
        self._default_drop: DropCallback = on_drop or (lambda camera, reason, now: None)
        self._queues = {camera: _Queue(size, max_latency_s, self._default_drop) for camera in cameras}
        self._order = list(cameras)
        self._first: list[Hashable] = []
        self._wake = threading.Condition()
        self._closed = False
        self._exclusive = exclusive
        #: With ``exclusive``: cameras whose frame a worker holds (taken, not yet released).
        self._busy: set[Hashable] = set()

    @property
    def max_latency_s(self) -> float:
        """The latency bound of the queues given at construction (the first of them)."""
        return next(iter(self._queues.values())).max_latency_s if self._queues else 0.0

    @max_latency_s.setter
    def max_latency_s(self, value: float) -> None:
        self.set_max_latency(value, [key for key in self._queues if key not in self._first])

    def set_max_latency(self, value: float, keys: Sequence[Hashable]) -> None:
        """A new latency bound for the queues of ``keys``."""
        with self._wake:
            for key in keys:
                self._queues[key].max_latency_s = value

    def add_queue(self, key: Hashable, *, size: int, max_latency_s: float, on_drop: DropCallback | None = None,
                  first: bool = False) -> None:
        """One more queue, with its own bounds and drop callback; ``first``: served before the others.

        Raises:
            ValueError: a size below 1, or a key already queued.
        """
        _check_size(size)
        with self._wake:
            if key in self._queues:
                msg = f"a queue {key!r} exists already"
                raise ValueError(msg)
            self._queues[key] = _Queue(size, max_latency_s, on_drop or self._default_drop)
            (self._first if first else self._order).append(key)

    def put(self, camera: Hashable, message: Any, now: float) -> None:
        """Queue a frame received at ``now`` (monotonic seconds)."""
        with self._wake:
            queue = self._queues[camera]
            while len(queue.items) >= queue.size:
                queue.items.popleft()
                queue.on_drop(camera, OVERFLOW, now)
            queue.items.append((message, now))
            # A worker woken for a camera another one holds would go back to sleep.
            if self._exclusive:
                self._wake.notify_all()
            else:
                self._wake.notify()

    def take(self, now_fn: Callable[[], float], timeout: float = 0.5) -> QueuedFrame | None:
        """Block until some camera has a frame that has not waited too long, or the queues close.

        The queues added with ``first`` are looked at before the others. With ``exclusive``,
        cameras another worker holds are passed over, and the camera of the frame returned
        stays held until :meth:`release`.

        Args:
            now_fn: the clock that stamped :meth:`put` (``time.monotonic``).
            timeout: how long one wait lasts before the queues are looked at again.

        Returns:
            The next frame, or ``None`` once :meth:`close` was called.
        """
        with self._wake:
            while not self._closed:
                now = now_fn()
                for order in (self._first, self._order):
                    taken = self._take_from(order, now)
                    if taken is not None:
                        return taken
                self._wake.wait(timeout=timeout)
        return None

    def _take_from(self, order: list[Hashable], now: float) -> QueuedFrame | None:
        for index, camera in enumerate(order):
            queue = self._queues[camera]
            while queue.items and now - queue.items[0][1] > queue.max_latency_s:
                queue.items.popleft()
                queue.on_drop(camera, LATE, now)
            if queue.items and camera not in self._busy:
                message, received_at = queue.items.popleft()
                if self._exclusive:
                    self._busy.add(camera)
                # The next search starts after this camera.
                order[:] = order[index + 1:] + order[:index + 1]
                return QueuedFrame(camera, message, received_at)
        return None

    def release(self, camera: Hashable) -> None:
        """The worker is done with the frame it took of ``camera``: its next frame may be taken."""
        with self._wake:
            self._busy.discard(camera)
            self._wake.notify_all()

    def pending(self, camera: Hashable) -> int:
        """Frames of ``camera`` waiting now."""
        with self._wake:
            return len(self._queues[camera].items)

    def close(self) -> None:
        """Wake every waiting :meth:`take`; it returns ``None`` from now on."""
        with self._wake:
            self._closed = True
            self._wake.notify_all()


def _check_size(size: int) -> None:
    if size < 1:
        msg = f"queue size must be at least 1, got {size}"
        raise ValueError(msg)
