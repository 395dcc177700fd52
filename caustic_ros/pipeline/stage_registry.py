"""The stages a run is made of, by name, as ``caustic-ros replay --stages`` and ``run`` choose them."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from caustic_ros.core.correction import CorrectionConfig
from caustic_ros.core.features import FeatureConfig
from caustic_ros.core.stereo_odometry import StereoOdometryConfig
from caustic_ros.errors import ConfigError
from caustic_ros.pipeline.correct_stage import CorrectStage, KeyframeSchedule
from caustic_ros.pipeline.feature_stage import FeatureStage
from caustic_ros.pipeline.odometry_stage import OdometryStage
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoStage

#: Every stage, in the order a frame goes through them.
STAGE_NAMES = ("masks", "features", "odometry", "correct")
#: The correction costs about half a second per keyframe: it runs when asked for.
DEFAULT_STAGES = ("masks", "features", "odometry")
#: What each stage reads from an earlier one (correct also uses the odometry's poses when it runs).
REQUIRES = {"features": "masks", "odometry": "features", "correct": "masks"}
#: The stages a single camera (no rig) cannot run.
STEREO_ONLY = ("odometry", "correct")


def parse_stages(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"masks,features"`` -> ``("masks", "features")``, checked and in pipeline order.

    Raises:
        ConfigError: an unknown stage, or one without the stage it reads from.
    """
    names = [name.strip() for name in (text.split(",") if isinstance(text, str) else text) if name.strip()]
    unknown = [name for name in names if name not in STAGE_NAMES]
    if unknown or not names:
        msg = f"stages must be a comma-separated list of {', '.join(STAGE_NAMES)}, got {text!r}"
        raise ConfigError(msg)
    for name in names:
        needed = REQUIRES.get(name)
        if needed and needed not in names:
            msg = f"the {name} stage needs the {needed} stage before it: add {needed} to the stages"
            raise ConfigError(msg)
    return tuple(name for name in STAGE_NAMES if name in names)


def stereo_stage_factory(stages: Sequence[str], *, features: FeatureConfig | None = None,
                         odometry: StereoOdometryConfig | None = None, odom_frame: str = "odom",
                         correction: CorrectionConfig | None = None,
                         schedule: KeyframeSchedule | None = None) -> Callable[[CameraPair], list[StereoStage]] | None:
    """``factory(rig)`` -> fresh stereo stages for one rig, in pipeline order, or None when only masks run.

    A single camera gets the features stage only: the odometry and the corrector need a rig's
    two views of one instant (:data:`STEREO_ONLY`).
    """
    chosen = [name for name in stages if name in ("features", "odometry", "correct")]
    if not chosen:
        return None

    def factory(rig: CameraPair) -> list[StereoStage]:
        made: list[StereoStage] = []
        if "features" in chosen:
            made.append(FeatureStage(rig.namespace, features))
        if rig.is_mono:
            return made
        if "odometry" in chosen:
            made.append(OdometryStage(rig.namespace, odometry, odom_frame=odom_frame))
        if "correct" in chosen:
            made.append(CorrectStage(rig, correction, schedule))
        return made

    return factory
