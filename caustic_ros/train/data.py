"""Labelled images for training: R-CAUSTIC folders or the synthetic world, and patch batches.

Images are held in memory downscaled to ``max_side`` (R-CAUSTIC frames are 4000x3000;
the random zoom of :mod:`caustic_ros.train.augment` still shows caustics at many line
widths). Large datasets are read through an :class:`ImagePool` that holds a random
subset and is refreshed every epoch, like the paper's 10 images per subset per epoch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch

from caustic_ros.core.light_field import GAIN_THRESHOLD
from caustic_ros.core.segmentation import Segmenter
from caustic_ros.core.temporal import TemporalConfig, TemporalReference
from caustic_ros.datasets.errors import DatasetError
from caustic_ros.datasets.patches import sliding_window_corners
from caustic_ros.datasets.rcaustic import CausticSample, LabelledImage, load_sample
from caustic_ros.train.augment import AugmentConfig, augmented_patch

if TYPE_CHECKING:
    from caustic_ros.synth.render import SynthFrame

#: Path of in-memory synthetic samples, which have no file.
_NO_PATH = Path()


@dataclasses.dataclass(frozen=True)
class DataSplit:
    """Which samples train and which validate."""

    train: tuple[CausticSample, ...]
    validation: tuple[CausticSample, ...]


def split_samples(samples: Sequence[CausticSample], *, validation_fraction: float, seed: int) -> DataSplit:
    """Hold out validation samples: every ``val``/``validation`` split if any, else a seeded fraction.

    Raises:
        DatasetError: no samples, or too few to hold any out.
    """
    if not samples:
        msg = "no training samples"
        raise DatasetError(msg)
    named = [s for s in samples if s.split.lower() in ("val", "validation")]
    if named:
        rest = [s for s in samples if s.split.lower() not in ("val", "validation", "test")]
        if not rest:
            msg = "the datasets hold only validation/test splits, nothing to train on"
            raise DatasetError(msg)
        return DataSplit(train=tuple(rest), validation=tuple(named))
    pool = [s for s in samples if s.split.lower() != "test"]
    if len(pool) < 2:
        msg = f"need at least 2 images to hold one out for validation, got {len(pool)}"
        raise DatasetError(msg)
    order = np.random.default_rng([seed, 0x5A1]).permutation(len(pool))
    count = min(len(pool) - 1, max(1, round(validation_fraction * len(pool))))
    held = set(order[:count].tolist())
    return DataSplit(train=tuple(s for i, s in enumerate(pool) if i not in held),
                     validation=tuple(s for i, s in enumerate(pool) if i in held))


def load_limited(sample: CausticSample, max_side: int) -> LabelledImage:
    """:func:`load_sample`, downscaled so that the longer side is at most ``max_side``."""
    labelled = load_sample(sample)
    return _limit(labelled, max_side)


def _limit(labelled: LabelledImage, max_side: int) -> LabelledImage:
    height, width = labelled.mask.shape
    scale = max_side / max(height, width)
    if scale >= 1.0:
        return labelled
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    image = cv2.resize(labelled.image, size, interpolation=cv2.INTER_AREA)
    mask = cv2.resize(labelled.mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) >= 0.5
    bright = None
    if labelled.bright is not None:
        bright = cv2.resize(labelled.bright.astype(np.float32), size, interpolation=cv2.INTER_AREA) >= 0.5
    return LabelledImage(image=image, mask=mask, sample=labelled.sample, bright=bright)


class ImagePool:
    """The training images in memory: all of them, or a random ``capacity`` refreshed per epoch.

    ``extra`` images (e.g. rendered synthetic frames) are always part of :attr:`images`.
    """

    def __init__(self, samples: Sequence[CausticSample], *, capacity: int, max_side: int,
                 rng: np.random.Generator, extra: Sequence[LabelledImage] = ()) -> None:
        self.samples = tuple(samples)
        self.capacity = capacity
        self.max_side = max_side
        self.extra = tuple(extra)
        self._rng = rng
        self._loaded: list[LabelledImage] = []
        self.refresh()

    @property
    def images(self) -> list[LabelledImage]:
        return self._loaded + list(self.extra)

    def refresh(self) -> None:
        """Load a new random subset (a no-op when every sample fits)."""
        if self._loaded and len(self.samples) <= self.capacity:
            return
        chosen = self._rng.permutation(len(self.samples))[:self.capacity]
        self._loaded = [load_limited(self.samples[i], self.max_side) for i in sorted(chosen.tolist())]


@dataclasses.dataclass(frozen=True)
class PatchBatch:
    """``images`` ``(B, 3, S, S) float32`` RGB / 255 (``(B, 4, S, S)`` with the temporal
    reference's luminance for the video model) and ``masks`` ``(B, 1, S, S) float32`` 0/1.

    ``bright`` is ``(B, 1, S, S) float32`` 0/1, the bright non-caustic object pixels (all
    zero where the source images do not know them). ``gain`` is ``(B, 1, S, S) float32``,
    the caustic gain of the light (NaN where the source images do not know it), or None.
    """

    images: torch.Tensor
    masks: torch.Tensor
    bright: torch.Tensor | None = None
    gain: torch.Tensor | None = None


def to_tensor_batch(patches: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                    bright: Sequence[np.ndarray] | None = None,
                    gain: Sequence[np.ndarray] | None = None) -> PatchBatch:
    """BGR uint8 patches and bool masks -> the contract's input layout (RGB / 255).

    Six-channel patches (frame and colour temporal reference, see
    :func:`render_synthetic_sequences`) become four channels: RGB, then the reference's
    luminance, as the video model takes them.
    """
    stacked = np.stack(patches)
    if stacked.shape[-1] == 6:
        luma = np.stack([cv2.cvtColor(np.ascontiguousarray(p[..., 3:]), cv2.COLOR_BGR2GRAY) for p in patches])
        stacked = np.concatenate([stacked[..., 2::-1], luma[..., None]], axis=-1)   # (B, S, S, 4)
    else:
        stacked = stacked[..., ::-1]                            # (B, S, S, 3) RGB
    images = torch.from_numpy(np.ascontiguousarray(stacked.transpose(0, 3, 1, 2))).float().div_(255.0)
    labels = torch.from_numpy(np.stack(masks).astype(np.float32))[:, None]
    bright_labels = None if bright is None else torch.from_numpy(np.stack(bright).astype(np.float32))[:, None]
    gains = None if gain is None else torch.from_numpy(np.stack(gain).astype(np.float32))[:, None]
    return PatchBatch(images=images, masks=labels, bright=bright_labels, gain=gains)


def _label_planes(labelled: LabelledImage) -> np.ndarray:
    """Mask, bright objects and gain (NaN where unknown) as one ``(H, W, 3) float32`` stack."""
    bright = labelled.bright if labelled.bright is not None else np.zeros_like(labelled.mask)
    gain = labelled.gain if labelled.gain is not None else np.full(labelled.mask.shape, np.nan, np.float32)
    return np.dstack([labelled.mask.astype(np.float32), bright.astype(np.float32), gain.astype(np.float32)])


def random_batch(images: Sequence[LabelledImage], *, batch_size: int, patch_size: int,
                 rng: np.random.Generator, augment: AugmentConfig) -> PatchBatch:
    """``batch_size`` augmented random patches, each from a uniformly chosen image."""
    if any(labelled.gain is not None for labelled in images):
        return _random_gain_batch(images, batch_size=batch_size, patch_size=patch_size, rng=rng, augment=augment)
    patches, masks, bright = [], [], []
    for index in rng.integers(0, len(images), size=batch_size):
        labelled = images[int(index)]
        if labelled.bright is None:
            patch, mask = augmented_patch(labelled.image, labelled.mask, patch_size, rng, augment)
            bright.append(np.zeros_like(mask))
        else:
            # One geometric transform for both label planes keeps them registered.
            planes = np.dstack([labelled.mask, labelled.bright])
            patch, patch_planes = augmented_patch(labelled.image, planes, patch_size, rng, augment)
            mask = patch_planes[..., 0]
            bright.append(patch_planes[..., 1])
        patches.append(patch)
        masks.append(mask)
    return to_tensor_batch(patches, masks, bright)


def _random_gain_batch(images: Sequence[LabelledImage], *, batch_size: int, patch_size: int,
                       rng: np.random.Generator, augment: AugmentConfig) -> PatchBatch:
    """:func:`random_batch` for images that know their gain field: the three label planes
    share one geometric transform."""
    patches, masks, bright, gain = [], [], [], []
    for index in rng.integers(0, len(images), size=batch_size):
        patch, planes = augmented_patch(images[int(index)].image, _label_planes(images[int(index)]), patch_size,
                                        rng, augment)
        patches.append(patch)
        masks.append(planes[..., 0] >= 0.5)
        bright.append(planes[..., 1] >= 0.5)
        gain.append(planes[..., 2])
    return to_tensor_batch(patches, masks, bright, gain)


def validation_batches(images: Sequence[LabelledImage], *, patch_size: int, max_patches: int,
                       batch_size: int, seed: int) -> list[PatchBatch]:
    """Fixed validation patches: the sliding window with stride = patch size, a seeded subset.

    Images smaller than a patch are enlarged to fit.
    """
    with_gain = any(labelled.gain is not None for labelled in images)
    patches, masks, bright, gain = [], [], [], []
    for labelled in images:
        image, mask = labelled.image, labelled.mask
        objects = labelled.bright if labelled.bright is not None else np.zeros_like(mask)
        field = labelled.gain if labelled.gain is not None else np.full(mask.shape, np.nan, np.float32)
        if min(mask.shape) < patch_size:
            scale = patch_size / min(mask.shape)
            size = (max(patch_size, round(mask.shape[1] * scale)), max(patch_size, round(mask.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
            mask = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
            objects = cv2.resize(objects.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
            field = cv2.resize(field.astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
        for corner in sliding_window_corners(0, *mask.shape, size=patch_size, stride=patch_size):
            window = (slice(corner.y, corner.y + patch_size), slice(corner.x, corner.x + patch_size))
            patches.append(image[window])
            masks.append(mask[window])
            bright.append(objects[window])
            gain.append(field[window])
    if len(patches) > max_patches:
        keep = np.sort(np.random.default_rng([seed, 0x7A1]).permutation(len(patches))[:max_patches])
        patches = [patches[i] for i in keep]
        masks = [masks[i] for i in keep]
        bright = [bright[i] for i in keep]
        gain = [gain[i] for i in keep]
    return [to_tensor_batch(patches[i:i + batch_size], masks[i:i + batch_size], bright[i:i + batch_size],
                            gain[i:i + batch_size] if with_gain else None)
            for i in range(0, len(patches), batch_size)]


def weighted_bright_objects(frame: SynthFrame) -> np.ndarray:
    """The bright-object pixels a synthetic frame's loss weighs (``--bright-weight``).

    Every one outside the mask counts, also those a caustic reaches but saturates (which
    evaluation leaves out, see ``SynthFrame.unlit_bright_objects``): trained on the unlit
    ones alone, the same recipe flagged 6.5 % of them on held-out scenes instead of 3.2 %.
    """
    return frame.bright_object_mask & (frame.mask == 0)


def render_synthetic_images(families: Sequence[str], count: int, *, size: tuple[int, int], seed: int,
                            frames_per_scene: int = 3, light_field: bool = False,
                            widening: Collection[str] | None = None,
                            progress: Callable[[int, int], None] | None = None) -> list[LabelledImage]:
    """Render ``count`` labelled frames of the synthetic world in memory, families in turn.

    Each scene gives ``frames_per_scene`` frames at other wave times, positions and
    headings; the camera's field of view varies from 50 to 95 degrees and the frames go
    through JPEG as camera files do, before the ground truth is made.

    With ``light_field`` the frames carry their gain field and the physical mask (gain at
    least :data:`~caustic_ros.core.light_field.GAIN_THRESHOLD` above calm) instead of the
    paper's label, and the world is widened towards real water
    (:func:`~caustic_ros.synth.scene.widened_scene`), by
    :data:`~caustic_ros.synth.scene.TRAINING_WIDENING` unless ``widening`` names the factors.

    Args:
        families: scene families (:data:`caustic_ros.synth.seabed.SCENE_FAMILIES`).
        count: frames in total.
        size: ``(width, height)``.
        seed: the same arguments give the same frames.
        progress: called with ``(done, count)`` after each frame.

    Raises:
        caustic_ros.errors.ConfigError: unknown family.
    """
    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import nominal_pose, render_frame
    from caustic_ros.synth.scene import TRAINING_WIDENING, sample_scene_config, widened_scene

    factors = TRAINING_WIDENING if widening is None else tuple(widening)

    width, height = size
    rng = np.random.default_rng([seed, 0x5E7])
    images: list[LabelledImage] = []
    config = None
    for index in range(count):
        family = families[(index // frames_per_scene) % len(families)]
        if index % frames_per_scene == 0:
            config, shade_seed = sample_scene_config(family, rng), None
            if light_field:
                config, shade_seed = widened_scene(config, rng, factors)
        assert config is not None
        camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=float(rng.uniform(50.0, 95.0)))
        pose = nominal_pose(config, x_m=float(rng.uniform(0, config.seabed.size_m)),
                            y_m=float(rng.uniform(0, config.seabed.size_m)),
                            heading_rad=float(rng.uniform(0, 2 * np.pi)))
        frame = render_frame(config, time_s=float(rng.uniform(0.0, 600.0)), camera=camera, pose=pose,
                             seed=seed * 100003 + index, jpeg_quality=int(rng.integers(70, 96)),
                             shade_seed=shade_seed)
        sample = CausticSample(sample_id=f"synth_{index:05d}", split="synthetic", image_path=_NO_PATH,
                               mask_path=_NO_PATH, family=family)
        if light_field:
            physical = frame.gain >= np.float32(1.0 + GAIN_THRESHOLD)
            images.append(LabelledImage(image=frame.image, mask=physical, sample=sample,
                                        bright=frame.bright_object_mask & ~physical, gain=frame.gain))
        else:
            images.append(LabelledImage(image=frame.image, mask=frame.mask > 0, sample=sample,
                                        bright=weighted_bright_objects(frame)))
        if progress:
            progress(index + 1, count)
    return images


def render_synthetic_sequences(families: Sequence[str], count: int, *, size: tuple[int, int], seed: int,
                               first_pass: Segmenter, temporal: TemporalConfig = TemporalConfig(),
                               rate_hz: float = 10.0, sequence_frames: int = 20, sample_every: int = 2,
                               progress: Callable[[int, int], None] | None = None) -> list[LabelledImage]:
    """Render ``count`` labelled video frames, each with its temporal reference, in memory.

    Every sequence is a camera gliding (or, one in six, hovering) over a scene at
    ``rate_hz``; every frame goes through :class:`TemporalReference` as it would in the
    mask node, with ``first_pass`` giving the registration mask, and every
    ``sample_every``-th frame becomes a sample. The sample's image is ``(H, W, 6) uint8``:
    the BGR frame, then the BGR colour of its darkest registered view (reduced to
    luminance after augmentation, see :func:`to_tensor_batch`).

    Raises:
        caustic_ros.errors.ConfigError: unknown family.
    """
    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame, sample_trajectory
    from caustic_ros.synth.scene import sample_scene_config

    width, height = size
    rng = np.random.default_rng([seed, 0x5E9])
    images: list[LabelledImage] = []
    sequence = 0
    while len(images) < count:
        family = families[sequence % len(families)]
        config = sample_scene_config(family, rng)
        camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=float(rng.uniform(50.0, 95.0)))
        trajectory = sample_trajectory(config, rng)
        start = float(rng.uniform(0.0, 600.0))
        quality = int(rng.integers(70, 96))
        history = TemporalReference(temporal, colour=True)
        for frame_index in range(sequence_frames):
            time_s = frame_index / rate_hz
            frame = render_frame(config, time_s=start + time_s, camera=camera, pose=trajectory.pose_at(time_s),
                                 seed=seed * 100003 + sequence * 101 + frame_index, jpeg_quality=quality)
            reference = history.reference(frame.image, time_s, first_pass.probability(frame.image))
            if frame_index % sample_every != sample_every - 1 or len(images) >= count:
                continue
            sample = CausticSample(sample_id=f"synth_seq{sequence:04d}_{frame_index:02d}", split="synthetic",
                                   image_path=_NO_PATH, mask_path=_NO_PATH, family=family)
            images.append(LabelledImage(image=np.dstack([frame.image, reference]), mask=frame.mask > 0,
                                        sample=sample, bright=weighted_bright_objects(frame)))
            if progress:
                progress(len(images), count)
        sequence += 1
    return images
