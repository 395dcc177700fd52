"""Two image files of the same seabed, taken at different moments, corrected with each other.

What ``caustic-ros correct`` does: read both images (and their masks, or segment them
with the mask stage), correct the caustic pixels of each with the other's pixels
(:func:`caustic_ros.core.correction.correct_pair`) and write, per image that could be
corrected, ``<stem>_corrected.png``, ``<stem>_correction_mask.png``,
``<stem>_residual_mask.png`` and, when the pair was rectified, ``<stem>_disparity.png``.

Everything is read and checked before anything is written, and an image whose pair
could not be brought to a common geometry gets no files at all: an unchanged copy named
``_corrected`` would say it had been corrected.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.correction import CorrectionConfig, CorrectionResult, Keyframe, correct_pair
from caustic_ros.core.visualize import disparity_image
from caustic_ros.errors import ConfigError, ImageEncodingError
from caustic_ros.io.camera_model import load_camera_yaml
from caustic_ros.io.image_files import read_image, write_png
from caustic_ros.pipeline.mask_processor import MaskConfig

#: What each written file is called: ``<stem><suffix>``.
OUTPUT_SUFFIXES = ("_corrected.png", "_correction_mask.png", "_residual_mask.png", "_disparity.png")


@dataclasses.dataclass(frozen=True, eq=False)
class CorrectedImage:
    """One image of the pair, corrected with the other.

    Attributes:
        image: the input file.
        source: the file its pixels came from.
        result: what the corrector gave.
        written: the files written for it, empty when the pair was rejected.
        calibrated: a camera model was used.
    """

    image: Path
    source: Path
    result: CorrectionResult
    written: tuple[Path, ...]
    calibrated: bool

    @property
    def rejected(self) -> str:
        """Why the other image could not be used (one line), or ``""``."""
        if self.result.geometry is not None:
            return ""
        return next((report.rejected for report in self.result.sources if report.rejected), "no source was tried")

    @property
    def geometry(self) -> str:
        """``"calibrated rectified"``, ``"uncalibrated homography"`` ..., or ``""`` when rejected."""
        geometry = self.result.geometry
        if geometry is None:
            return ""
        return f"{'calibrated' if self.calibrated else 'uncalibrated'} {geometry.kind}"

    def summary(self) -> str:
        """One line: pixels replaced, caustic pixels left, the geometry used, or why there was none."""
        if self.rejected:
            return f"{self.image}: not corrected from {self.source.name}, nothing written: {self.rejected}"
        inliers = self.result.geometry.inliers if self.result.geometry is not None else 0
        return (f"{self.image} -> {self.written[0]}: {self.result.replaced} pixels replaced, "
                f"{self.result.unfilled} caustic pixels left unfilled, {self.geometry} geometry "
                f"({inliers} matches) from {self.source.name}")


def _check_image(path: Path, image: np.ndarray) -> np.ndarray:
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.dtype != np.uint8 or not (image.ndim == 2 or image.shape[2] == 3):
        channels = 1 if image.ndim == 2 else image.shape[2]
        msg = (f"{path} is {image.dtype.itemsize * 8}-bit with {channels} channels; correct takes 8-bit mono or "
               "BGR images")
        raise ImageEncodingError(msg)
    return image


def _read_mask(path: Path, image_path: Path, image: np.ndarray) -> np.ndarray:
    mask = read_image(path)
    if mask.ndim == 3:
        mask = mask.max(axis=2)
    if mask.shape != image.shape[:2]:
        msg = (f"mask {path} is {mask.shape[1]}x{mask.shape[0]}, its image {image_path} "
               f"{image.shape[1]}x{image.shape[0]}")
        raise ImageEncodingError(msg)
    return (mask > 0).astype(np.uint8) * 255


def _read_camera(path: Path, image: np.ndarray) -> CameraModel:
    camera = load_camera_yaml(path)
    if (camera.width, camera.height) != (image.shape[1], image.shape[0]):
        msg = (f"camera info {path} is for {camera.width}x{camera.height} images, the images are "
               f"{image.shape[1]}x{image.shape[0]}")
        raise ConfigError(msg)
    return camera


def _outputs(output_dir: Path, image: Path) -> list[Path]:
    return [output_dir / f"{image.stem}{suffix}" for suffix in OUTPUT_SUFFIXES]


def _check_outputs(output_dir: Path, images: tuple[Path, Path], inputs: list[Path]) -> None:
    if output_dir.exists() and not output_dir.is_dir():
        msg = f"--output-dir {output_dir} is a file, not a directory"
        raise ConfigError(msg)
    if images[0].stem == images[1].stem:
        msg = f"{images[0]} and {images[1]} have the same stem {images[0].stem!r}: their outputs would collide"
        raise ConfigError(msg)
    taken = {path.resolve(): path for path in inputs}
    for image in images:
        for out in _outputs(output_dir, image):
            if out.resolve() in taken:
                msg = f"refusing to overwrite the input {taken[out.resolve()]}"
                raise ConfigError(msg)


def correct_files(image_a: Path, image_b: Path, output_dir: Path, *, mask_a: Path | None = None,
                  mask_b: Path | None = None, camera_info: Path | None = None,
                  mask_config: MaskConfig | None = None,
                  config: CorrectionConfig = CorrectionConfig()) -> tuple[CorrectedImage, CorrectedImage]:
    """Correct two image files with each other and write the results into ``output_dir``.

    Args:
        image_a, image_b: 8-bit mono or BGR images of one size and channel count.
        output_dir: where the files go (created if missing; inputs are never overwritten).
        mask_a, mask_b: caustic masks (non-zero = caustic) of the images' size; a missing
            one is computed with the mask stage and ``mask_config``.
        camera_info: camera_calibration YAML of the camera that took both, or None.
        mask_config: the mask stage's settings (default: its defaults, the shipped model).
        config: the corrector's settings.

    Returns:
        Both images' outcomes, A's first; an image whose pair was rejected has no files.

    Raises:
        CausticError: an unreadable or unsuitable input, an output that would overwrite an
            input, an invalid setting, or a file that cannot be written (one line).
    """
    mask_config = mask_config or MaskConfig()
    mask_config.validate()
    image_paths = (Path(image_a), Path(image_b))
    mask_paths = (mask_a, mask_b)
    output_dir = Path(output_dir)
    inputs = [*image_paths, *(Path(p) for p in mask_paths if p is not None),
              *([Path(camera_info)] if camera_info is not None else [])]
    _check_outputs(output_dir, image_paths, inputs)
    images = [_check_image(path, read_image(path)) for path in image_paths]
    (first, second) = images
    if first.shape[:2] != second.shape[:2]:
        msg = (f"{image_paths[0]} is {first.shape[1]}x{first.shape[0]}, {image_paths[1]} "
               f"{second.shape[1]}x{second.shape[0]}: correct takes two images of one camera and size")
        raise ImageEncodingError(msg)
    if first.ndim != second.ndim:
        msg = f"{image_paths[0]} and {image_paths[1]} differ in channels (one mono, one colour)"
        raise ImageEncodingError(msg)
    masks: list[np.ndarray | None] = [None if path is None else _read_mask(Path(path), image_path, image)
                                      for path, image_path, image in zip(mask_paths, image_paths, images)]
    camera = None if camera_info is None else _read_camera(Path(camera_info), first)
    if any(mask is None for mask in masks):
        from caustic_ros.pipeline.mask_processor import MaskProcessor

        processor = MaskProcessor(mask_config)
        masks = [processor.process(image).caustic_mask if mask is None else mask for mask, image in zip(masks, images)]
    keyframes = [Keyframe(image, mask, camera=camera, name=path.name)
                 for image, mask, path in zip(images, masks, image_paths)]
    results = correct_pair(keyframes[0], keyframes[1], config)
    if any(result.geometry is not None for result in results):
        try:
            output_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # a parent that is a file, no permission
            msg = f"cannot create --output-dir {output_dir}: {exc.strerror or exc}"
            raise ConfigError(msg) from None
    corrected = []
    for path, source, result in zip(image_paths, image_paths[::-1], results):
        written: list[Path] = []
        if result.geometry is not None:
            corrected_path, correction_path, residual_path, disparity_path = _outputs(output_dir, path)
            arrays = [(corrected_path, result.corrected), (correction_path, result.correction_mask),
                      (residual_path, result.residual_mask)]
            if result.disparity is not None:
                arrays.append((disparity_path, disparity_image(result.disparity.left)))
            for target, array in arrays:
                write_png(target, array)
                written.append(target)
        corrected.append(CorrectedImage(image=path, source=source, result=result, written=tuple(written),
                                        calibrated=camera is not None))
    return corrected[0], corrected[1]
