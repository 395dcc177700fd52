"""The keyframe correction stage: caustic pixels of keyframes replaced from earlier keyframes.

Every ``keyframe_interval_s`` of stamps a stereo pair becomes a keyframe. Its cameras'
images (and masks) are corrected with :func:`caustic_ros.core.correction.correct_keyframe`
from the keyframes kept before it: both cameras of the rig, at least ``min_gap_s``
earlier so that the caustic network has moved (two cameras at one instant see the same
caustics: a rig pair cannot fill itself). With the odometry stage before it, each
keyframe carries its pose and the pairs are rectified with the calibration and the
relative pose; with the features' stereo depth too, the candidates are tried in the order
of the share of the keyframe's caustic pixels they are predicted to see clean
(:mod:`caustic_ros.core.keyframes`); otherwise newest first.

Per corrected camera it publishes, with the keyframe's header: ``image_corrected``,
``image_rect_corrected``, ``correction_mask``, ``residual_mask`` and ``keyframe_disparity``
(``stereo_msgs/DisparityImage``, as stereo_image_proc fills it: ``f`` the rectified focal
length, ``t`` the baseline in metres where the odometry gives it, 0 otherwise).
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.correction import CorrectionConfig, CorrectionResult, Keyframe, correct_keyframe
from caustic_ros.core.keyframes import rank_sources
from caustic_ros.core.stereo_odometry import TrackingState
from caustic_ros.errors import ConfigError, GeometryError
from caustic_ros.pipeline.stage import (
    DISPARITY_IMAGE,
    ENCODED_IMAGE,
    MONO8_IMAGE,
    DisparityPayload,
    EncodedImage,
    Output,
    StageResult,
    StereoFrame,
)
from caustic_ros.pipeline.stereo_runner import CameraPair

CORRECT_CAMERAS = ("left", "both")
#: Each corrected camera's outputs (last parts under the camera's namespace) and their kinds.
OUTPUT_KINDS = {"image_corrected": ENCODED_IMAGE, "image_rect_corrected": ENCODED_IMAGE,
                "correction_mask": MONO8_IMAGE, "residual_mask": MONO8_IMAGE, "keyframe_disparity": DISPARITY_IMAGE}
#: Encodings the corrected images keep; any other (16-bit, float) goes out as mono8 or bgr8,
#: the 8-bit images the corrector works on.
_KEPT_ENCODINGS = frozenset({"mono8", "8UC1", "bgr8", "8UC3", "rgb8", "bgra8", "rgba8", "bayer_rggb8", "bayer_bggr8",
                             "bayer_gbrg8", "bayer_grbg8"})


def _output_encoding(source_encoding: str, image: np.ndarray) -> str:
    if source_encoding in _KEPT_ENCODINGS and (image.ndim == 2) == (source_encoding in ("mono8", "8UC1")):
        return source_encoding
    return "bgr8" if image.ndim == 3 else "mono8"


def _under(namespace: str, camera: str) -> str:
    """``camera`` relative to ``namespace`` (``left`` for ``/stereo/left`` under ``/stereo``)."""
    prefix = namespace.rstrip("/") + "/"
    if not camera.startswith(prefix) or camera == prefix:
        msg = f"the corrector publishes under each camera: {camera} must lie under the rig namespace {namespace or '/'}"
        raise ConfigError(msg)
    return camera[len(prefix):]


@dataclasses.dataclass(frozen=True)
class KeyframeSchedule:
    """When a pair becomes a keyframe and which earlier keyframes may fill it.

    Attributes:
        keyframe_interval_s: stamps between two keyframes.
        min_gap_s: least time between a keyframe and a source: the caustics must have moved.
        history: keyframes (pairs) kept as sources.
        cameras: ``"left"`` corrects the left camera's keyframes, ``"both"`` both cameras'.
    """

    keyframe_interval_s: float = 0.5
    min_gap_s: float = 0.3
    history: int = 4
    cameras: str = "left"

    def __post_init__(self) -> None:
        checks = (
            (0.05 <= self.keyframe_interval_s <= 60.0,
             f"keyframe interval must be in [0.05, 60] s, got {self.keyframe_interval_s}"),
            (0.0 <= self.min_gap_s <= 60.0, f"min gap must be in [0, 60] s, got {self.min_gap_s}"),
            (1 <= self.history <= 32, f"keyframe history must be in [1, 32], got {self.history}"),
            (self.cameras in CORRECT_CAMERAS,
             f"correct cameras must be one of {', '.join(CORRECT_CAMERAS)}, got {self.cameras!r}"),
        )
        for ok, msg in checks:
            if not ok:
                raise ConfigError(msg)


@dataclasses.dataclass
class CorrectionCounts:
    """What the stage did over a run, for summaries and diagnostics."""

    keyframes: int = 0
    corrected: int = 0
    replaced_px: int = 0
    caustic_px: int = 0
    unfilled_px: int = 0
    rejected_sources: int = 0
    last_rejection: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class _Kept:
    keyframe: Keyframe
    camera: str
    frame_id: str
    encoding: str = ""


class CorrectStage:
    """Keyframe-pair correction (paper Sec. 3) as a stereo stage.

    Args:
        rig: the rig; its cameras must lie under its namespace, since the outputs go to each
            camera's namespace (``/stereo/left/image_corrected``) as a stereo stage's topics
            are named from the rig's.
        config: the corrector's settings.
        schedule: keyframes and sources.
        masks_stage: the frame stage whose value carries each camera's ``mask``.
        features_stage: the stereo stage whose value's ``cloud`` gives the scene depth
            that ranks the sources (:mod:`caustic_ros.core.keyframes`).
        odometry_stage: the stereo stage whose value carries the left camera's ``pose``
            and ``state`` (used when it ran before this one and tracks).
    """

    name: ClassVar[str] = "correct"

    def __init__(self, rig: CameraPair, config: CorrectionConfig | None = None, schedule: KeyframeSchedule | None = None,
                 *, masks_stage: str = "masks", features_stage: str = "features",
                 odometry_stage: str = "odometry") -> None:
        self.rig = rig
        self.namespace = rig.namespace
        self._camera_names = {camera: _under(rig.namespace, camera) for camera in (rig.left, rig.right)}
        self.config = config or CorrectionConfig()
        self.schedule = schedule or KeyframeSchedule()
        self.masks_stage = masks_stage
        self.features_stage = features_stage
        self.odometry_stage = odometry_stage
        self.counts = CorrectionCounts()
        self._history: collections.deque[tuple[_Kept, _Kept]] = collections.deque(maxlen=self.schedule.history)
        self._last_keyframe_ns: int | None = None

    def outputs(self) -> dict[str, str]:
        cameras = self._camera_names.values() if self.schedule.cameras == "both" else [self._camera_names[self.rig.left]]
        return {f"{camera}/{name}": kind for camera in cameras for name, kind in OUTPUT_KINDS.items()}

    def process(self, pair: StereoFrame, upstream: Mapping[str, StageResult]) -> StageResult:
        """Correct the pair when it is a keyframe; otherwise nothing.

        Raises:
            GeometryError: a pair without masks, or images and masks of different sizes.
        """
        if self._last_keyframe_ns is not None and (
                pair.stamp_ns - self._last_keyframe_ns < self.schedule.keyframe_interval_s * 1e9):
            return StageResult(value=None)
        self._last_keyframe_ns = pair.stamp_ns
        left_pose, right_pose = self._poses(pair, upstream)
        kept = (_Kept(self._keyframe(pair.left, pair.left_results, left_pose), pair.left.camera, pair.left.frame_id,
                      pair.left.encoding),
                _Kept(self._keyframe(pair.right, pair.right_results, right_pose), pair.right.camera,
                      pair.right.frame_id, pair.right.encoding))
        self.counts.keyframes += 1
        outputs: list[Output] = []
        results: dict[str, CorrectionResult] = {}
        targets = kept if self.schedule.cameras == "both" else kept[:1]
        depth_m = self._scene_depth(upstream)
        for target in targets:
            sources = self._sources(target, pair.stamp_ns, depth_m)
            if not sources:
                continue
            result = correct_keyframe(target.keyframe, sources, self.config)
            results[target.camera] = result
            self._count(target, result)
            outputs.extend(self._outputs(target, result, pair.stamp_ns))
        self._history.append(kept)
        return StageResult(value=results, outputs=tuple(outputs))

    def summary(self) -> dict[str, Any]:
        counts = self.counts
        return {"keyframes": counts.keyframes, "corrected": counts.corrected, "replaced_px": counts.replaced_px,
                "unfilled_share": round(counts.unfilled_px / counts.caustic_px, 4) if counts.caustic_px else None,
                "rejected_sources": counts.rejected_sources}

    def _keyframe(self, frame: Any, results: Mapping[str, Any], pose: np.ndarray | None) -> Keyframe:
        mask_result = results.get(self.masks_stage)
        if mask_result is None:
            msg = f"correction needs the {self.masks_stage} stage: no mask for {frame.camera}"
            raise GeometryError(msg)
        camera: CameraModel | None = frame.camera_model
        if camera is not None and (camera.width, camera.height) != (frame.image.shape[1], frame.image.shape[0]):
            msg = (f"{frame.camera}/camera_info is {camera.width}x{camera.height}, its image "
                   f"{frame.image.shape[1]}x{frame.image.shape[0]}")
            raise GeometryError(msg)
        image = frame.image
        if image.ndim == 3 and image.shape[2] == 4:
            image = np.ascontiguousarray(image[..., :3])
        if image.dtype == np.uint16:  # 16-bit cameras are corrected (and published) at 8 bits
            image = (image >> 8).astype(np.uint8)
        return Keyframe(image=image, mask=np.asarray(mask_result.mask), stamp_s=frame.stamp_s, camera=camera,
                        pose=pose, name=f"{frame.camera}@{frame.stamp_s:.3f}")

    def _poses(self, pair: StereoFrame, upstream: Mapping[str, StageResult]) -> tuple[np.ndarray | None, ...]:
        odometry = upstream.get(self.odometry_stage)
        estimate = None if odometry is None else odometry.value
        # A held or predicted pose (lost track) would place pixels wrongly; the first frame's
        # (initialising: the map's origin) is as good as any tracked one.
        if estimate is None or getattr(estimate, "state", TrackingState.LOST) == TrackingState.LOST:
            return None, None
        left = np.asarray(estimate.pose, np.float64)
        right = None
        left_model, right_model = pair.left.camera_model, pair.right.camera_model
        if left_model is not None and right_model is not None:
            right = left @ _left_T_right(left_model, right_model)
        return left, right

    def _sources(self, target: _Kept, stamp_ns: int, depth_m: float | None) -> list[Keyframe]:
        earliest = stamp_ns - self.schedule.min_gap_s * 1e9
        candidates = [kept.keyframe for pair in self._history for kept in pair
                      if kept.keyframe.stamp_s * 1e9 <= earliest + 1]
        return [rank.keyframe for rank in rank_sources(target.keyframe, candidates, depth_m=depth_m)]

    def _scene_depth(self, upstream: Mapping[str, StageResult]) -> float | None:
        """The median depth of the pair's stereo features (the features stage's points), if any."""
        features = upstream.get(self.features_stage)
        cloud = getattr(getattr(features, "value", None), "cloud", None)
        if cloud is None or not len(cloud):
            return None
        depths = np.asarray(cloud.points, np.float64)[:, 2]
        depths = depths[np.isfinite(depths) & (depths > 0)]
        return float(np.median(depths)) if len(depths) >= 10 else None

    def _count(self, target: _Kept, result: CorrectionResult) -> None:
        counts = self.counts
        counts.corrected += 1
        counts.replaced_px += result.replaced
        counts.unfilled_px += result.unfilled
        counts.caustic_px += int(np.count_nonzero(target.keyframe.mask))
        for report in result.sources:
            if report.rejected:
                counts.rejected_sources += 1
                counts.last_rejection = f"{report.name}: {report.rejected}"

    def _outputs(self, target: _Kept, result: CorrectionResult, stamp_ns: int) -> list[Output]:
        encoding = _output_encoding(target.encoding, result.corrected)

        def output(name: str, payload_kind: str, payload: Any) -> Output:
            return Output(self.namespace, f"{self._camera_names[target.camera]}/{name}", payload_kind, payload,
                          stamp_ns, target.frame_id)

        # The camera's own encoding where it is an 8-bit one (the corrector works on 8-bit images).
        outputs = [output("image_corrected", ENCODED_IMAGE, EncodedImage(result.corrected, encoding)),
                   output("correction_mask", MONO8_IMAGE, result.correction_mask),
                   output("residual_mask", MONO8_IMAGE, result.residual_mask)]
        if result.rectified_corrected is not None and result.disparity is not None and result.geometry is not None:
            outputs.append(output("image_rect_corrected", ENCODED_IMAGE,
                                  EncodedImage(result.rectified_corrected, encoding)))
            outputs.append(output("keyframe_disparity", DISPARITY_IMAGE,
                                  DisparityPayload(disparity=result.disparity.left,
                                                   focal_px=result.geometry.rectified_focal_px,
                                                   baseline_m=result.geometry.baseline_m,
                                                   min_disparity=float(result.disparity.min_disparity),
                                                   max_disparity=float(result.disparity.min_disparity
                                                                       + result.disparity.num_disparities - 1))))
        return outputs


def _left_T_right(left: CameraModel, right: CameraModel) -> np.ndarray:
    """``(4, 4)``: right optical frame -> left optical frame of a rectified rig (REP-104 ``R``, ``P``)."""
    baseline = float((left.P[0, 3] - right.P[0, 3]) / right.P[0, 0])
    transform = np.eye(4)
    transform[:3, :3] = left.R.T @ right.R
    transform[:3, 3] = left.R.T @ np.array([baseline, 0.0, 0.0])
    return transform
