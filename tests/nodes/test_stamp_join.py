"""StampJoin: frames joined by stamp, pass by pass, so that stamps starting over are neither refused nor mixed."""

from __future__ import annotations

import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.nodes.stamp_join import FOLLOWED_JUMP, IN_ORDER, NEW_JUMP, StampJoin

MS = 1_000_000


def test_left_and_right_within_the_slop_are_joined_and_the_rest_wait() -> None:
    join = StampJoin(("L", "R"), queue_size=5, slop_s=0.01)
    assert join.add("L", 100 * MS, "L100").joined is None
    joined = join.add("R", 105 * MS, "R105").joined
    assert joined is not None and joined.items == ("L100", "R105") and joined.stamps_ns == (100 * MS, 105 * MS)
    assert join.add("R", 200 * MS, "R200").joined is None  # 20 ms from L220: beyond the slop
    assert join.add("L", 220 * MS, "L220").joined is None
    assert (join.waiting("L"), join.waiting("R")) == (1, 1)


def test_a_full_queue_pushes_its_oldest_item_out_and_counts_it() -> None:
    join = StampJoin(("L", "R"), queue_size=2)
    results = [join.add("L", stamp * MS, stamp) for stamp in (1, 2, 3)]
    assert [r.unmatched for r in results] == [{}, {}, {"L": 1}]
    assert join.unmatched["L"] == 1 and join.waiting("L") == 2
    assert join.add("R", 1 * MS, "R1").joined is None  # L1 is gone: R1 waits
    assert join.add("R", 3 * MS, "R3").joined.items == (3, "R3")


def test_stamps_that_start_over_join_the_new_frames_not_the_old_ones_of_the_same_stamp() -> None:
    join = StampJoin(("L", "R"), queue_size=10)
    for stamp in range(1, 6):  # the first pass: left 5 never gets its right frame
        join.add("L", stamp * MS, f"old L{stamp}")
        if stamp < 5:
            assert join.add("R", stamp * MS, f"old R{stamp}").joined.items == (f"old L{stamp}", f"old R{stamp}")
    first = join.add("L", 1 * MS, "new L1")  # a bag played again: the same stamps
    assert (first.jump, first.previous_stamp_ns, first.joined) == (NEW_JUMP, 5 * MS, None)
    assert join.jumps == 1
    # The old left 5 still waits in the first pass, where the right camera still is: an old
    # right 5 arriving late still gets it.
    late = join.add("R", 5 * MS, "old R5")
    assert late.jump == IN_ORDER and late.joined.items == ("old L5", "old R5")
    follow = join.add("R", 1 * MS, "new R1")
    assert follow.jump == FOLLOWED_JUMP and follow.joined.items == ("new L1", "new R1")
    assert join.jumps == 1  # one jump, seen on both cameras


def test_a_pass_no_camera_is_on_any_more_ends_and_what_waits_in_it_is_counted() -> None:
    join = StampJoin(("L", "R"), queue_size=10)
    join.add("L", 50 * MS, "old L50")  # its right frame never comes
    join.add("R", 40 * MS, "old R40")  # nor this one's left
    join.add("L", 1 * MS, "new L1")
    ended = join.add("R", 1 * MS, "new R1")
    assert ended.joined.items == ("new L1", "new R1")
    assert ended.unmatched == {"L": 1, "R": 1}
    assert (join.waiting("L"), join.waiting("R")) == (0, 0)
    # and the new pass goes on as the first did
    join.add("L", 2 * MS, "new L2")
    assert join.add("R", 2 * MS, "new R2").joined.items == ("new L2", "new R2")


def test_an_image_and_its_mask_join_on_equal_stamps_only() -> None:
    join = StampJoin(("image", "mask"), queue_size=3)
    assert join.add("mask", 9, "m9").joined is None  # its image was lost
    assert join.add("image", 10, "i10").joined is None
    assert join.add("mask", 10, "m10").joined.items == ("i10", "m10")
    assert join.waiting("mask") == 1


def test_a_repeated_stamp_replaces_the_waiting_item_and_counts_the_old_one() -> None:
    join = StampJoin(("L", "R"), queue_size=3)
    join.add("L", 10, "first")
    assert join.add("L", 10, "second").unmatched == {"L": 1}
    assert join.add("R", 10, "R").joined.items == ("second", "R")


def test_flush_counts_everything_still_waiting() -> None:
    join = StampJoin(("L", "R"), queue_size=3)
    join.add("L", 10, "a")
    join.add("R", 30, "b")
    assert join.flush() == 2 and join.unmatched == {"L": 1, "R": 1}


def test_bad_arguments_are_refused_in_one_line() -> None:
    with pytest.raises(ConfigError, match="two distinct streams"):
        StampJoin(("L",), queue_size=3)
    with pytest.raises(ConfigError, match="queue_size"):
        StampJoin(("L", "R"), queue_size=0)
    with pytest.raises(ConfigError, match="unknown stream"):
        StampJoin(("L", "R"), queue_size=3).add("X", 1, None)
