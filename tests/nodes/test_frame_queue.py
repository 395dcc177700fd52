"""FrameQueues: a short queue per camera, served in turn, dropping only past the bounds."""

from __future__ import annotations

import threading

from caustic_ros.nodes.frame_queue import LATE, OVERFLOW, FrameQueues


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_burst_within_the_queue_size_is_kept_whole_and_in_order() -> None:
    clock, drops = Clock(), []
    queues = FrameQueues(["/left"], size=4, max_latency_s=0.5, on_drop=lambda *d: drops.append(d))
    for index in range(3):  # three frames of a burst at one instant
        queues.put("/left", index, clock.now)
    taken = [queues.take(clock, timeout=0.01) for _ in range(3)]
    assert [item.message for item in taken] == [0, 1, 2]
    assert drops == []


def test_a_full_queue_drops_its_oldest_frame_and_says_so() -> None:
    clock, drops = Clock(), []
    queues = FrameQueues(["/left"], size=2, max_latency_s=10.0, on_drop=lambda *d: drops.append(d))
    for index in range(3):
        queues.put("/left", index, clock.now)
    assert drops == [("/left", OVERFLOW, 0.0)]
    assert [queues.take(clock, timeout=0.01).message for _ in range(2)] == [1, 2]


def test_size_one_keeps_only_the_newest_frame() -> None:
    clock = Clock()
    queues = FrameQueues(["/left"], size=1, max_latency_s=10.0)
    for index in range(5):
        queues.put("/left", index, clock.now)
    assert queues.take(clock, timeout=0.01).message == 4
    assert queues.pending("/left") == 0


def test_frames_older_than_the_latency_bound_are_dropped_as_late() -> None:
    clock, drops = Clock(), []
    queues = FrameQueues(["/left"], size=8, max_latency_s=0.5, on_drop=lambda *d: drops.append(d))
    queues.put("/left", "old", 0.0)
    queues.put("/left", "older-but-fresh", 0.4)
    clock.now = 0.6
    item = queues.take(clock, timeout=0.01)
    assert (item.message, item.received_at) == ("older-but-fresh", 0.4)
    assert drops == [("/left", LATE, 0.6)]


def test_cameras_are_served_in_turn_so_that_none_starves() -> None:
    clock = Clock()
    queues = FrameQueues(["/left", "/right"], size=8, max_latency_s=10.0)
    for index in range(3):
        queues.put("/left", f"L{index}", clock.now)
    queues.put("/right", "R0", clock.now)
    order = [queues.take(clock, timeout=0.01).message for _ in range(4)]
    assert order == ["L0", "R0", "L1", "L2"]


def test_close_wakes_a_waiting_taker() -> None:
    queues = FrameQueues(["/left"], size=2, max_latency_s=1.0)
    results = []
    taker = threading.Thread(target=lambda: results.append(queues.take(Clock(), timeout=5.0)))
    taker.start()
    queues.close()
    taker.join(timeout=2.0)
    assert not taker.is_alive() and results == [None]


def test_an_exclusive_camera_goes_to_one_worker_at_a_time_and_the_others_are_served_meanwhile() -> None:
    clock = Clock()
    queues = FrameQueues(["/left", "/right"], size=8, max_latency_s=10.0, exclusive=True)
    for name in ("L0", "L1"):
        queues.put("/left", name, clock.now)
    queues.put("/right", "R0", clock.now)
    first = queues.take(clock, timeout=0.01)
    second = queues.take(clock, timeout=0.01)
    assert (first.message, second.message) == ("L0", "R0")  # L1 waits while L0 is worked on
    results = []
    taker = threading.Thread(target=lambda: results.append(queues.take(clock, timeout=0.01)))
    taker.start()
    taker.join(timeout=0.2)
    assert taker.is_alive() and not results  # nothing takeable: /left held, /right empty
    queues.release("/left")
    taker.join(timeout=2.0)
    assert [item.message for item in results] == ["L1"]
    queues.close()


def test_queues_added_first_are_served_before_the_cameras_with_their_own_bounds_and_callbacks() -> None:
    clock, camera_drops, pair_drops = Clock(), [], []
    queues = FrameQueues(["/left"], size=8, max_latency_s=10.0, on_drop=lambda *d: camera_drops.append(d))
    queues.add_queue("pairs", size=1, max_latency_s=0.5, on_drop=lambda *d: pair_drops.append(d), first=True)
    queues.put("/left", "L0", clock.now)
    queues.put("pairs", "P0", clock.now)
    queues.put("pairs", "P1", clock.now)  # a queue of one: P0 is pushed out
    assert pair_drops == [("pairs", OVERFLOW, 0.0)] and camera_drops == []
    assert [queues.take(clock, timeout=0.01).message for _ in range(2)] == ["P1", "L0"]
    queues.put("pairs", "P2", 0.0)
    queues.put("/left", "L1", 0.0)
    clock.now = 1.0  # past the pairs' bound, within the cameras'
    assert queues.take(clock, timeout=0.01).message == "L1"
    assert pair_drops[-1] == ("pairs", LATE, 1.0)
    queues.set_max_latency(0.1, ["/left"])
    queues.put("/left", "L2", 0.0)
    queues.put("/left", "L3", 0.95)
    assert queues.take(clock, timeout=0.01).message == "L3" and camera_drops == [("/left", LATE, 1.0)]
