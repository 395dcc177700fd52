"""Which earlier keyframes to fill a keyframe's caustic pixels from, best first.

A good source sees the target's caustic pixels, and sees them clean: the caustic network
must have moved on (a time gap), the views must overlap, and the seabed points under the
target's caustics must fall on the source's clean pixels. With poses (the odometry) and a
scene depth (the stereo features' median), the seabed is taken as a plane facing the
target camera at that depth: its homography carries the source's mask onto the target,
and the share of the target's caustic pixels that land clean in the source ranks the
candidates. Without them, the newest candidate comes first (the most overlap on a moving
vehicle).

numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from caustic_ros.core.correction import Keyframe

#: Masks are compared this many times smaller: ranking needs shares, not pixels.
_SCALE = 4


@dataclasses.dataclass(frozen=True)
class SourceRank:
    """A candidate source and what the plane predicts of it.

    Attributes:
        keyframe: the candidate.
        overlap: share of the target's pixels the candidate sees (NaN: no prediction).
        clean_share: share of the target's caustic pixels the candidate sees clean (NaN: no prediction).
    """

    keyframe: Keyframe
    overlap: float = float("nan")
    clean_share: float = float("nan")


def plane_homography(target: Keyframe, source: Keyframe, depth_m: float) -> np.ndarray:
    """``(3, 3)`` target pixel -> source pixel for a plane facing the target camera at ``depth_m``.

    ``H = K_s (R - t n^T / d) K_t^-1`` with ``n = (0, 0, 1)``, lens distortion ignored.

    Raises:
        ValueError: a keyframe without a camera model or pose, or a depth that is not positive.
    """
    if target.camera is None or source.camera is None or target.pose is None or source.pose is None:
        msg = "a plane homography needs both keyframes' camera models and poses"
        raise ValueError(msg)
    if not depth_m > 0:
        msg = f"the scene depth must be > 0 m, got {depth_m}"
        raise ValueError(msg)
    source_T_target = np.linalg.inv(np.asarray(source.pose, np.float64)) @ np.asarray(target.pose, np.float64)
    rotation, translation = source_T_target[:3, :3], source_T_target[:3, 3]
    normal = np.array([0.0, 0.0, 1.0])
    homography = source.camera.K @ (rotation + np.outer(translation, normal) / depth_m) @ np.linalg.inv(target.camera.K)
    return homography / homography[2, 2]


def predict(target: Keyframe, source: Keyframe, depth_m: float) -> SourceRank:
    """Overlap and clean share of ``source`` for ``target`` under the plane at ``depth_m``."""
    homography = plane_homography(target, source, depth_m)
    width, height = target.size
    small = (max(1, width // _SCALE), max(1, height // _SCALE))
    scale = np.diag([_SCALE, _SCALE, 1.0])
    # Target pixel (small) -> source pixel (small): for each target pixel, sample the source there.
    to_source = np.linalg.inv(scale) @ homography @ scale
    source_width, source_height = source.size
    source_small = (max(1, source_width // _SCALE), max(1, source_height // _SCALE))
    clean = cv2.resize((~source.caustic).astype(np.uint8), source_small, interpolation=cv2.INTER_NEAREST)
    seen = cv2.warpPerspective(np.ones(source_small[::-1], np.uint8), to_source, small,
                               flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderValue=0) > 0
    seen_clean = cv2.warpPerspective(clean, to_source, small, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                     borderValue=0) > 0
    caustic = cv2.resize(target.caustic.astype(np.uint8), small, interpolation=cv2.INTER_NEAREST) > 0
    overlap = float(seen.mean())
    clean_share = float(seen_clean[caustic].mean()) if caustic.any() else overlap
    return SourceRank(keyframe=source, overlap=overlap, clean_share=clean_share)


def rank_sources(target: Keyframe, candidates: Sequence[Keyframe], *, depth_m: float | None = None,
                 min_overlap: float = 0.2) -> list[SourceRank]:
    """The candidates best first: by predicted clean share where poses and depth allow, else newest first.

    Candidates predicted to overlap the target by less than ``min_overlap`` are left out.
    """
    predictable = (depth_m is not None and depth_m > 0 and target.pose is not None and target.camera is not None
                   and all(c.pose is not None and c.camera is not None for c in candidates))
    if not predictable:
        return [SourceRank(keyframe=c) for c in sorted(candidates, key=lambda c: -c.stamp_s)]
    ranks = [predict(target, candidate, float(depth_m)) for candidate in candidates]
    kept = [rank for rank in ranks if rank.overlap >= min_overlap]
    return sorted(kept, key=lambda rank: (-rank.clean_share, -rank.keyframe.stamp_s))
