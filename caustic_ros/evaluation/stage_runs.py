"""A rendered stereo sequence through the real stereo stages, as the node and the replay run them.

One rendering of a :class:`~caustic_ros.evaluation.stereo_sequences.StereoSequence` feeds
three conditions side by side, frame by frame, each through a
:class:`~caustic_ros.pipeline.stereo_runner.StereoRunner` with stages of its own:

- :data:`CAUSTIC_FREE`: the calm-surface references with no mask (there is nothing to
  mask), the upper bound;
- :data:`UNMASKED`: the caustic frames with no mask, what a pipeline blind to caustics sees;
- :data:`DEFAULT`: the caustic frames with the masks the mask stage makes of them
  (by default the shipped model), as the live node and the replay publish them.

Frames are dropped as soon as every condition has seen them, so a 640x480 sequence costs
the memory of one stereo sample whatever its length.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.stereo_sequences import StereoSample, StereoSequence
from caustic_ros.evaluation.trajectory_metrics import StampedPoses
from caustic_ros.pipeline.feature_stage import StereoFeatureSet
from caustic_ros.pipeline.stage import Frame, MaskStage
from caustic_ros.pipeline.stage_registry import DEFAULT_STAGES, stereo_stage_factory
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoRunner, StereoStage

CAUSTIC_FREE = "caustic-free"
UNMASKED = "unmasked"
DEFAULT = "default"
#: Every condition, in the order tables list them.
CONDITIONS = (CAUSTIC_FREE, UNMASKED, DEFAULT)

#: Called with every processed pair's features: ``(condition, sample, features)``.
FeatureSink = Callable[[str, StereoSample, StereoFeatureSet], None]
#: ``factory(rig)`` -> fresh stereo stages for one rig, as :func:`stereo_stage_factory` makes them.
StageFactory = Callable[[CameraPair], Sequence[StereoStage]]


@dataclasses.dataclass(frozen=True, eq=False)
class ConditionRun:
    """What the stereo stages made of one sequence under one condition.

    Attributes:
        condition: one of :data:`CONDITIONS`.
        pairs: stereo pairs the stages processed.
        failed: pairs a stage refused (counted by the runner, nothing published).
        last_error: the last refusal's reason, empty when none.
        stamps_s: ``(N,) float64`` stamps of the odometry's estimates (empty without odometry).
        poses: ``(N, 4, 4) float64`` odom_T_left of those estimates.
        summaries: each stereo stage's own ``summary()``, by stage name.
    """

    condition: str
    pairs: int
    failed: int
    last_error: str
    stamps_s: np.ndarray
    poses: np.ndarray
    summaries: Mapping[str, Mapping[str, Any]]

    def trajectory(self) -> StampedPoses:
        """The odometry's estimates as a trajectory.

        Raises:
            GeometryError: no estimates, or stamps out of order.
        """
        return StampedPoses.create(self.stamps_s, self.poses)


def sequence_rig(sequence: StereoSequence) -> CameraPair:
    """The rig a sequence's frames come from; each sequence gets namespaces of its own, so no
    history of one (a video model's temporal reference) reaches another."""
    # Dives of one family and seed may differ by path and altitude.
    namespace = f"/eval/{sequence.family}_{sequence.seed}_{sequence.path}_{round(100 * sequence.left_pose(0)[2, 3])}cm"
    return CameraPair.of(f"{namespace}/left", f"{namespace}/right")


def run_stages_on_sequence(sequence: StereoSequence, *, mask_stage: MaskStage | None,
                           conditions: Sequence[str] = CONDITIONS, stage_factory: StageFactory | None = None,
                           on_features: FeatureSink | None = None) -> dict[str, ConditionRun]:
    """Render ``sequence`` once and run every condition's stereo stages on it, in stamp order.

    Args:
        sequence: the rendered sequence (moving, for odometry).
        mask_stage: the mask stage of the :data:`DEFAULT` condition; it sees each caustic
            frame once, in time order, under the camera's namespace (its stream).
        conditions: which of :data:`CONDITIONS` to run.
        stage_factory: the stereo stages of each condition; default the replay's default
            stages (features, then odometry) with their default parameters.
        on_features: called with each processed pair's features, e.g. to score them.

    Returns:
        One :class:`ConditionRun` per condition, by name.

    Raises:
        ConfigError: an unknown condition, or :data:`DEFAULT` without a mask stage.
        ImageEncodingError, ModelError: the mask stage failed on a frame.
    """
    unknown = [condition for condition in conditions if condition not in CONDITIONS]
    if unknown or not conditions:
        msg = f"conditions must be some of {', '.join(CONDITIONS)}, got {list(conditions)}"
        raise ConfigError(msg)
    if DEFAULT in conditions and mask_stage is None:
        msg = f"the {DEFAULT} condition needs a mask stage"
        raise ConfigError(msg)
    factory = stage_factory or stereo_stage_factory(DEFAULT_STAGES)
    assert factory is not None
    rig = sequence_rig(sequence)
    runners = {condition: StereoRunner([rig], factory) for condition in conditions}
    left_camera, right_camera = sequence.left_camera, sequence.right_camera
    for sample in sequence:
        stamp_ns = int(round(sample.stamp_s * 1e9))
        for condition, runner in runners.items():
            outcome = None
            for camera, rendered, model in ((rig.left, sample.left, left_camera),
                                            (rig.right, sample.right, right_camera)):
                image = rendered.reference if condition == CAUSTIC_FREE else rendered.image
                frame = Frame(camera, image, stamp_ns, model.frame_id, model)
                results = {}
                if condition == DEFAULT:
                    assert mask_stage is not None
                    results[mask_stage.name] = mask_stage.process(frame).value
                outcome = runner.offer(frame, results) or outcome
            if outcome is not None and on_features is not None and "features" in outcome.results:
                on_features(condition, sample, outcome.results["features"].value)
    return {condition: _condition_run(condition, runner, rig) for condition, runner in runners.items()}


def _condition_run(condition: str, runner: StereoRunner, rig: CameraPair) -> ConditionRun:
    runner.flush()
    stamps_s, poses = np.zeros(0), np.zeros((0, 4, 4))
    summaries: dict[str, Mapping[str, Any]] = {}
    for stage in runner.stages(rig):
        summary = getattr(stage, "summary", None)
        if summary is not None:
            summaries[stage.name] = summary()
        estimates = getattr(stage, "poses", None)
        if stage.name == "odometry" and estimates is not None:
            stamps_ns, stage_poses = estimates
            stamps_s = np.asarray(stamps_ns, dtype=np.float64) * 1e-9
            poses = np.asarray(stage_poses, dtype=np.float64)
    return ConditionRun(condition=condition, pairs=runner.counts.pairs[rig.namespace],
                        failed=runner.counts.failed[rig.namespace],
                        last_error=runner.counts.last_error.get(rig.namespace, ""), stamps_s=stamps_s, poses=poses,
                        summaries=summaries)
