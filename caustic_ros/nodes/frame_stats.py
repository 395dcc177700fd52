"""Per-camera frame accounting for a node's ``/diagnostics`` (plain code, no rclpy).

A camera's frames are *received* (the subscription saw them), *dropped* (they waited
longer than the latency bound, newer frames found the queue full, or, in the stereo
nodes, they found no partner: each drop with its reason), *rejected* (undecodable or
unusable input), *failed* (the processor raised) or *processed* (a mask was published).
Events that lose nothing but that an integrator must hear of (a time jump back, an odometry
that lost its track) are *notices*: like drops they turn the status to WARN while they
are recent, with their words as the summary.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading

#: Diagnostic levels as diagnostic_msgs/DiagnosticStatus defines them.
LEVEL_OK, LEVEL_WARN, LEVEL_ERROR, LEVEL_STALE = 0, 1, 2, 3


@dataclasses.dataclass(frozen=True)
class FrameStatsSnapshot:
    """Counters since start plus rate and latency over the last ``window_s`` seconds."""

    received: int
    processed: int
    dropped: int
    dropped_late: int
    rejected: int
    failed: int
    rate_hz: float
    latency_mean_ms: float
    latency_median_ms: float
    latency_p95_ms: float
    latency_max_ms: float
    recent_dropped: int
    recent_rejected: int
    recent_failed: int
    seconds_since_last_frame: float | None
    last_error: str
    #: Totals of dropped inputs by reason (``late``, ``overflow``, ...).
    dropped_by_reason: dict[str, int] = dataclasses.field(default_factory=dict)
    #: The newest notice within the window, ``""`` without one.
    recent_notice: str = ""

    @property
    def level(self) -> int:
        """ERROR on recent processor failures, WARN on recent drops or rejections,
        STALE when no frame arrived recently, OK otherwise."""
        if self.recent_failed:
            return LEVEL_ERROR
        if self.recent_dropped or self.recent_rejected or self.recent_notice:
            return LEVEL_WARN
        if self.seconds_since_last_frame is None or self.seconds_since_last_frame > 5.0:
            return LEVEL_STALE
        return LEVEL_OK

    @property
    def summary(self) -> str:
        if self.recent_failed:
            return f"processing failed on {self.recent_failed} recent frames: {self.last_error}"
        if self.recent_rejected or self.recent_dropped:
            summary = f"{self.recent_rejected} frames rejected, {self.recent_dropped} dropped recently"
            return f"{summary}; {self.recent_notice}" if self.recent_notice else summary
        if self.recent_notice:
            return self.recent_notice
        if self.seconds_since_last_frame is None:
            return "no frames received yet"
        if self.seconds_since_last_frame > 5.0:
            return f"no frames for {self.seconds_since_last_frame:.0f} s"
        return f"{self.rate_hz:.1f} Hz, {self.latency_mean_ms:.0f} ms"


class FrameStats:
    """Thread-safe counters for one camera stream.

    Args:
        window_s: how far back rate, latency and the ``recent_*`` counts look.
    """

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._lock = threading.Lock()
        self._totals = collections.Counter[str]()
        self._events: collections.deque[tuple[float, str, float]] = collections.deque()
        self._last_frame_time: float | None = None
        self._last_error = ""
        self._notices: collections.deque[tuple[float, str]] = collections.deque()

    def _record(self, now: float, kind: str, latency_s: float = 0.0) -> None:
        self._totals[kind] += 1
        self._events.append((now, kind, latency_s))

    def received(self, now: float) -> None:
        with self._lock:
            self._totals["received"] += 1
            self._last_frame_time = now

    def dropped(self, now: float, *, late: bool = False, reason: str = "") -> None:
        """An input dropped unprocessed, for ``reason`` (``late`` when it waited past the
        latency bound; without one, ``late`` or ``overflow``: pushed out of a full queue)."""
        reason = reason or ("late" if late else "overflow")
        with self._lock:
            self._record(now, "dropped")
            self._totals[f"dropped:{reason}"] += 1
            if reason == "late":
                self._totals["dropped_late"] += 1

    def notice(self, now: float, text: str) -> None:
        """Something to warn about that lost no input (a time jump back, an odometry re-initialised)."""
        with self._lock:
            self._notices.append((now, text))

    def rejected(self, now: float, error: str) -> None:
        with self._lock:
            self._record(now, "rejected")
            self._last_error = error

    def failed(self, now: float, error: str) -> None:
        with self._lock:
            self._record(now, "failed")
            self._last_error = error

    def processed(self, now: float, latency_s: float) -> None:
        with self._lock:
            self._record(now, "processed", latency_s)

    def snapshot(self, now: float) -> FrameStatsSnapshot:
        with self._lock:
            while self._events and self._events[0][0] < now - self.window_s:
                self._events.popleft()
            while self._notices and self._notices[0][0] < now - self.window_s:
                self._notices.popleft()
            recent = collections.Counter(kind for _, kind, _ in self._events)
            latencies = sorted(latency for _, kind, latency in self._events if kind == "processed")
            done_times = [t for t, kind, _ in self._events if kind == "processed"]
            span = done_times[-1] - done_times[0] if len(done_times) > 1 else 0.0
            return FrameStatsSnapshot(
                received=self._totals["received"],
                processed=self._totals["processed"],
                dropped=self._totals["dropped"],
                dropped_late=self._totals["dropped_late"],
                rejected=self._totals["rejected"],
                failed=self._totals["failed"],
                rate_hz=(len(done_times) - 1) / span if span > 0 else 0.0,
                latency_mean_ms=1e3 * sum(latencies) / len(latencies) if latencies else 0.0,
                latency_median_ms=1e3 * _quantile(latencies, 0.5),
                latency_p95_ms=1e3 * _quantile(latencies, 0.95),
                latency_max_ms=1e3 * latencies[-1] if latencies else 0.0,
                recent_dropped=recent["dropped"],
                recent_rejected=recent["rejected"],
                recent_failed=recent["failed"],
                seconds_since_last_frame=None if self._last_frame_time is None else now - self._last_frame_time,
                last_error=self._last_error,
                dropped_by_reason={key.removeprefix("dropped:"): count for key, count in self._totals.items()
                                   if key.startswith("dropped:")},
                recent_notice=self._notices[-1][1] if self._notices else "",
            )


def _quantile(ordered: list[float], q: float) -> float:
    """The nearest-rank ``q`` quantile of sorted values (0.0 for none)."""
    if not ordered:
        return 0.0
    return ordered[max(0, math.ceil(q * len(ordered)) - 1)]
