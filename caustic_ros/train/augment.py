"""Training-patch augmentation for generalisation to real underwater photographs.

The synthetic world varies seabeds and caustics; this module varies the camera and the
water: scale (caustic line width), orientation, colour casts, exposure, contrast, haze,
blur, sensor noise and JPEG re-compression. Geometric changes are applied to the mask
too; photometric ones only to the image. numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from caustic_ros.datasets.errors import DatasetError


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    """Ranges and probabilities of every augmentation (the defaults are the training ones).

    Attributes:
        scale_range: log-uniform zoom before cropping; 0.5 makes caustics 2x thinner.
        flip_rotate: random flips and 90-degree rotations.
        colour_probability: per-channel gains with a blue-green bias and a hue shift.
        exposure_probability: exposure, gamma and contrast changes.
        haze_probability: blend towards a blue-green veil (backscatter, turbidity).
        blur_probability: defocus, Gaussian or motion blur.
        noise_probability: Gaussian plus signal-dependent (Poisson-like) noise.
        jpeg_probability: JPEG re-compression at a random quality.
    """

    # Every variation stays in, but at most every other patch gets each. Trained for the same
    # 12 minutes on 256 px patches, the heavier settings (0.3-0.8, zooms down to 0.25) scored
    # a caustic F1 of 0.688 on unseen seabed families, these 0.701.
    scale_range: tuple[float, float] = (0.5, 2.0)
    flip_rotate: bool = True
    colour_probability: float = 0.5
    exposure_probability: float = 0.5
    haze_probability: float = 0.2
    blur_probability: float = 0.15
    noise_probability: float = 0.3
    jpeg_probability: float = 0.3

    @classmethod
    def none(cls) -> AugmentConfig:
        """Plain crops: for validation."""
        return cls(scale_range=(1.0, 1.0), flip_rotate=False, colour_probability=0.0, exposure_probability=0.0,
                   haze_probability=0.0, blur_probability=0.0, noise_probability=0.0, jpeg_probability=0.0)


def augmented_patch(image: np.ndarray, mask: np.ndarray, size: int, rng: np.random.Generator,
                    config: AugmentConfig = AugmentConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Cut one augmented ``size x size`` training patch out of a labelled image.

    Args:
        image: ``(H, W, 3) uint8`` BGR, or ``(H, W, 6)``: a BGR frame and its BGR temporal
            reference, which get the same camera and water (one random draw for both).
        mask: ``(H, W) bool``, True = caustic, or ``(H, W, K)`` label planes that all get
            the image's geometric transform (bool planes stay bool; float32 planes, such
            as masks stacked with a gain field, are resampled without thresholding).
        size: side of the patch in pixels.
        rng: random source (the only one used, so a seeded generator repeats the patch).
        config: what to vary.

    Returns:
        ``(size, size, 3) uint8`` BGR patch and the ``(size, size)`` (or ``(size, size, K)``)
        bool mask.

    Raises:
        DatasetError: the image is smaller than 8 px; images smaller than ``size`` are
            zoomed in until a patch fits.
    """
    patch, patch_mask = _scaled_crop(image, mask, size, rng, config.scale_range)
    if config.flip_rotate:
        patch, patch_mask = _flip_rotate(patch, patch_mask, rng)
    if patch.shape[2] == 6:
        draw = int(rng.integers(2**63))
        frame = photometric(patch[..., :3], np.random.default_rng(draw), config)
        reference = photometric(np.ascontiguousarray(patch[..., 3:]), np.random.default_rng(draw), config)
        return np.dstack([frame, reference]), patch_mask
    return photometric(patch, rng, config), patch_mask


def photometric(image: np.ndarray, rng: np.random.Generator, config: AugmentConfig = AugmentConfig()) -> np.ndarray:
    """Camera and water variations of a ``(H, W, 3) uint8`` BGR image; returns the same layout."""
    out = image
    if rng.random() < config.colour_probability:
        out = _hue_shift(out, float(rng.uniform(-12.0, 12.0)))
    linear = out.astype(np.float32) * np.float32(1.0 / 255.0)
    if rng.random() < config.colour_probability:
        # Water absorbs red first: red gains spread lower than blue and green ones.
        gains = np.array([rng.uniform(0.7, 1.3), rng.uniform(0.7, 1.3), rng.uniform(0.35, 1.2)], np.float32)
        linear = linear * gains
    if rng.random() < config.haze_probability:
        veil = np.array([rng.uniform(0.35, 0.75), rng.uniform(0.35, 0.75), rng.uniform(0.05, 0.35)], np.float32)
        transmission = np.float32(rng.uniform(0.55, 0.95))
        linear = linear * transmission + veil * (1.0 - transmission)
    if rng.random() < config.exposure_probability:
        linear = linear * np.float32(2.0 ** rng.uniform(-1.2, 0.8))
        mean = linear.mean()
        linear = (linear - mean) * np.float32(rng.uniform(0.6, 1.4)) + mean
        linear = np.clip(linear, 0.0, 1.0) ** np.float32(np.exp(rng.uniform(np.log(0.6), np.log(1.6))))
    if rng.random() < config.blur_probability:
        linear = _blur(linear, rng)
    if rng.random() < config.noise_probability:
        sigma = np.float32(rng.uniform(0.0, 0.03))
        shot = np.float32(rng.uniform(0.0, 0.04))
        noise = rng.standard_normal(linear.shape, dtype=np.float32)
        linear = linear + noise * (sigma + shot * np.sqrt(np.clip(linear, 0.0, 1.0)))
    out = (np.clip(linear, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if rng.random() < config.jpeg_probability:
        ok, encoded = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(25, 96))])
        if ok:
            out = cv2.imdecode(encoded, cv2.IMREAD_COLOR)
    return out


def _scaled_crop(image: np.ndarray, mask: np.ndarray, size: int, rng: np.random.Generator,
                 scale_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    height, width = mask.shape[:2]
    # A zoom below size / min(H, W) would need a source window larger than the image.
    smallest = size / min(height, width)
    low, high = max(scale_range[0], smallest), max(scale_range[1], smallest)
    if min(height, width) < 8:
        msg = f"a {width}x{height} image is too small to cut training patches from"
        raise DatasetError(msg)
    scale = float(np.exp(rng.uniform(np.log(low), np.log(high)))) if high > low else low
    source = min(int(round(size / scale)), height, width)
    y = int(rng.integers(0, height - source + 1))
    x = int(rng.integers(0, width - source + 1))
    patch = image[y:y + source, x:x + source]
    patch_mask = mask[y:y + source, x:x + source]
    if source != size:
        interpolation = cv2.INTER_AREA if source > size else cv2.INTER_LINEAR
        patch = _resize(patch, (size, size), interpolation)
        # Area-averaged coverage >= 0.5 keeps thin lines about as wide as they are.
        coverage = cv2.resize(patch_mask.astype(np.float32), (size, size), interpolation=interpolation)
        # Float planes (a gain field) are resampled as they are.
        patch_mask = coverage >= 0.5 if patch_mask.dtype == bool else coverage
    return np.ascontiguousarray(patch), np.ascontiguousarray(patch_mask)


def _resize(image: np.ndarray, size: tuple[int, int], interpolation: int) -> np.ndarray:
    # OpenCV's area and linear resizing take at most 4 channels; a frame and its reference have 6.
    if image.ndim == 3 and image.shape[2] > 4:
        return np.dstack([cv2.resize(np.ascontiguousarray(image[..., i:i + 3]), size, interpolation=interpolation)
                          for i in range(0, image.shape[2], 3)])
    return cv2.resize(image, size, interpolation=interpolation)


def _flip_rotate(image: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    turns = int(rng.integers(0, 4))
    if turns:
        image, mask = np.rot90(image, turns), np.rot90(mask, turns)
    if rng.random() < 0.5:
        image, mask = image[:, ::-1], mask[:, ::-1]
    return np.ascontiguousarray(image), np.ascontiguousarray(mask)


def _hue_shift(image: np.ndarray, degrees: float) -> np.ndarray:
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    # OpenCV stores 8-bit hue as degrees / 2 in 0..179.
    hue = (hsv[:, :, 0].astype(np.int16) + int(round(degrees / 2.0))) % 180
    hsv[:, :, 0] = hue.astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def _blur(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    kind = int(rng.integers(0, 3))
    if kind == 0:
        radius = int(rng.integers(1, 4))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1)).astype(np.float32)
    elif kind == 1:
        return cv2.GaussianBlur(image, (0, 0), float(rng.uniform(0.5, 1.8)))
    else:
        length = int(rng.integers(3, 10))
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2, :] = 1.0
        rotation = cv2.getRotationMatrix2D(((length - 1) / 2.0, (length - 1) / 2.0), float(rng.uniform(0, 180)), 1.0)
        kernel = cv2.warpAffine(kernel, rotation, (length, length))
    kernel /= max(float(kernel.sum()), 1e-6)
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT_101)
