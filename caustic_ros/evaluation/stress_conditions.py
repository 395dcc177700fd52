"""Held-out stress conditions of the stereo evaluation: worlds and flights nothing was tuned on.

The families' sequences fly one straight lane at one altitude with a few degrees of wobble
over textured seabeds, which flatters a front end. Each stress condition is a row of its
own beside the families (``caustic-ros eval --features --odometry --stress``):

- ``weak_seabed``: fine sand, silt or smooth rock of a few per cent of contrast with one
  strong object in view (a survey target, a checkerboard, a white stone), on a lane flown
  slowly (0.1 m/s) over it, so the object stays in view;
- ``lawnmower``: a leg, a slowed half-circle turn and the return leg, holding 0.5, 1 and
  1.5 m in turn, rolling and pitching by up to 10 degrees, the speed swinging by 50 %;
- ``orbit``: a circle of 0.5 m radius climbing from 1.5 to 3 m, up to 10 degrees of roll
  and pitch;
- ``hover``: station keeping at 0.7 m with 3 cm of sway, 2 cm of heave and 5 degrees.

The path conditions fly over the evaluation's families in turn (sequence ``i`` over family
``i mod n``). None of them is drawn by training: the weak seabed is an evaluation-only
family (:data:`~caustic_ros.synth.seabed.EVALUATION_FAMILIES`) and the paths are planned
by :mod:`caustic_ros.synth.paths`, which training does not use.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.stereo_sequences import StereoSequence, stereo_sequence


@dataclasses.dataclass(frozen=True)
class StressCondition:
    """One stress condition.

    Attributes:
        name: the row's name.
        path: the path flown, one of :data:`~caustic_ros.synth.paths.PATH_KINDS`.
        family: the seabed family, or None for the evaluation's families in turn.
        seconds: duration of each sequence.
        speed_mps: mean speed.
        description: what it stresses, for the heading.
    """

    name: str
    path: str
    family: str | None
    seconds: float
    speed_mps: float
    description: str


#: The stress conditions, in table order.
STRESS_CONDITIONS: tuple[StressCondition, ...] = (
    StressCondition("weak_seabed", "lane", "weak_seabed", 5.0, 0.1,
                    "low-contrast sand, silt or rock with one strong object, lane"),
    StressCondition("lawnmower", "lawnmower", None, 12.0, 0.25,
                    "leg, turn, return leg at 0.5-1-1.5 m, roll and pitch <= 10 deg, speed +-50 %"),
    StressCondition("orbit", "orbit", None, 12.0, 0.2, "0.5 m circle climbing 1.5 -> 3 m, roll and pitch <= 10 deg"),
    StressCondition("hover", "hover", None, 8.0, 0.0, "station keeping at 0.7 m, 3 cm sway, 5 deg"),
)
STRESS_NAMES: tuple[str, ...] = tuple(condition.name for condition in STRESS_CONDITIONS)


def stress_condition(name: str) -> StressCondition:
    """The stress condition called ``name``.

    Raises:
        ConfigError: no such condition.
    """
    for condition in STRESS_CONDITIONS:
        if condition.name == name:
            return condition
    msg = f"unknown stress condition {name!r}; known: {', '.join(STRESS_NAMES)}"
    raise ConfigError(msg)


def stress_sequences(condition: StressCondition, *, families: Sequence[str], sequences: int, seed: int,
                     size: tuple[int, int], seconds: float | None = None) -> list[StereoSequence]:
    """The sequences of one stress condition, rendered lazily.

    Args:
        condition: the stress condition.
        families: the families a path condition flies over, in turn.
        sequences: how many sequences.
        seed: seed of the first; the others follow it.
        size: ``(width, height)`` of the frames.
        seconds: duration of each sequence; None for the condition's own.

    Raises:
        ConfigError: no family to fly over, or what :func:`stereo_sequence` refuses.
    """
    if condition.family is None and not families:
        msg = f"the {condition.name} stress condition needs families to fly over"
        raise ConfigError(msg)
    duration = condition.seconds if seconds is None else seconds
    return [stereo_sequence(condition.family or families[index % len(families)], seconds=duration,
                            seed=seed + index, size=size, speed_mps=condition.speed_mps, path=condition.path)
            for index in range(sequences)]
