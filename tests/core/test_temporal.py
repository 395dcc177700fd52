"""The temporal reference: registration of a moving camera, darkest view, history rules."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.temporal import TemporalConfig, TemporalReference
from caustic_ros.errors import ConfigError

SIZE = (320, 240)


def _seabed(seed: int = 0) -> np.ndarray:
    """A large textured, non-repeating grey 'seabed' with blobs of many sizes."""
    rng = np.random.default_rng(seed)
    base = rng.random((900, 900)).astype(np.float32)
    texture = sum(cv2.GaussianBlur(base, (0, 0), s) * w for s, w in ((1.5, 0.6), (4, 1.0), (12, 1.5)))
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    return (40 + 120 * texture).astype(np.uint8)


def _caustic_lines(shape: tuple[int, int], phase: float) -> np.ndarray:
    """A bright moving network of thin lines (``(H, W) bool``), different at every phase."""
    height, width = shape
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    field = np.sin(x / 9.0 + 3.1 * phase) + np.sin(y / 11.0 - 2.3 * phase) + np.sin((x + y) / 13.0 + 1.7 * phase)
    return np.abs(field - 1.2) < 0.12


def _sequence(count: int, *, step_px: float = 4.0, caustics: bool = True):
    """Frames of a camera gliding over the seabed: ``(image, caustic mask, clean image, offset)``."""
    seabed = _seabed()
    width, height = SIZE
    for k in range(count):
        x0, y0 = 100 + step_px * k, 120 + 0.5 * step_px * k
        shift = np.float32([[1, 0, -x0], [0, 1, -y0]])
        clean = cv2.warpAffine(seabed, shift, (width, height), flags=cv2.INTER_LINEAR)
        lines = _caustic_lines((height, width), phase=0.9 * k) if caustics else np.zeros((height, width), bool)
        image = clean.copy()
        image[lines] = np.minimum(255, image[lines].astype(np.int16) + 90).astype(np.uint8)
        yield cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), lines, clean, (x0, y0)


def test_reference_registers_a_moving_camera_and_removes_moving_caustics() -> None:
    history = TemporalReference(TemporalConfig(frames=4, interval_s=0.2))
    depths = []
    for k, (image, lines, clean, _) in enumerate(_sequence(14)):
        reference = history.reference(image, 0.1 * k, lines)
        depths.append(history.depth)
    assert history.resets == 0
    assert depths[0] == 0 and depths[-1] == 4
    assert depths == sorted(depths)
    # On the last frame's caustic lines the reference shows the seabed under them again.
    inner = np.zeros_like(lines)
    inner[20:-20, 20:-20] = True
    on_lines = lines & inner
    excess_image = (image[..., 0].astype(float) - clean)[on_lines].mean()
    excess_reference = (reference.astype(float) - clean)[on_lines].mean()
    assert excess_image > 60
    assert abs(excess_reference) < 8, excess_reference
    # Registered, not smeared: away from the lines the reference matches the seabed.
    assert np.abs(reference.astype(float) - clean)[inner & ~lines].mean() < 4


def test_reference_is_the_frame_itself_without_history() -> None:
    image, lines, _, _ = next(_sequence(1))
    history = TemporalReference(TemporalConfig(frames=4))
    reference = history.reference(image, 0.0, lines)
    np.testing.assert_array_equal(reference, cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    assert history.depth == 0
    off = TemporalReference(TemporalConfig(frames=0))
    for k, (image, lines, _, _) in enumerate(_sequence(3)):
        np.testing.assert_array_equal(off.reference(image, 0.1 * k, lines), cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
        assert off.depth == 0


def test_reference_is_never_brighter_than_the_frame() -> None:
    history = TemporalReference(TemporalConfig(frames=3, interval_s=0.0))
    for k, (image, lines, _, _) in enumerate(_sequence(6)):
        reference = history.reference(image, 0.1 * k, lines)
        assert reference.shape == image.shape[:2] and reference.dtype == np.uint8
        assert np.all(reference <= cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))


def test_kept_frames_are_spaced_by_the_interval() -> None:
    history = TemporalReference(TemporalConfig(frames=8, interval_s=0.35))
    for k, (image, lines, _, _) in enumerate(_sequence(11)):
        history.reference(image, 0.1 * k, lines)
    # Kept at 0.0, 0.4, 0.8: the frame at 1.0 s saw three earlier frames.
    assert history.depth == 3


@pytest.mark.parametrize("case", ["gap", "backwards", "resized"])
def test_history_restarts_on_a_gap_a_jump_back_or_a_new_size(case: str) -> None:
    history = TemporalReference(TemporalConfig(frames=4, interval_s=0.0, max_gap_s=1.0))
    frames = list(_sequence(4))
    for k, (image, lines, _, _) in enumerate(frames[:3]):
        history.reference(image, 0.1 * k, lines)
    assert history.depth == 2
    image, lines, _, _ = frames[3]
    if case == "gap":
        history.reference(image, 5.0, lines)
    elif case == "backwards":
        history.reference(image, 0.05, lines)
    else:
        history.reference(cv2.resize(image, (160, 120)), 0.3, cv2.resize(lines.astype(np.uint8), (160, 120)))
    assert history.depth == 0
    assert history.resets == 1


def test_history_restarts_when_registration_fails() -> None:
    history = TemporalReference(TemporalConfig(frames=4, interval_s=0.0))
    flat = np.full((SIZE[1], SIZE[0], 3), 90, np.uint8)  # no texture: nothing to register on
    no_caustics = np.zeros(flat.shape[:2], bool)
    for k in range(3):
        history.reference(flat, 0.1 * k, no_caustics)
    assert history.depth == 0
    assert history.resets == 2


def test_colour_reference_takes_the_darkest_pixel_colour() -> None:
    history = TemporalReference(TemporalConfig(frames=2, interval_s=0.0), colour=True)
    grey = TemporalReference(TemporalConfig(frames=2, interval_s=0.0))
    for k, (image, lines, _, _) in enumerate(_sequence(4)):
        tinted = image.copy()
        tinted[..., 2] = tinted[..., 2] // 2
        colour = history.reference(tinted, 0.1 * k, lines)
        luma = grey.reference(tinted, 0.1 * k, lines)
    assert colour.shape == tinted.shape
    # The luminance of the colour reference is the luminance reference, up to interpolation rounding.
    assert np.abs(cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY).astype(int) - luma).mean() < 1.0


def test_bad_configuration_is_a_config_error() -> None:
    for config in (TemporalConfig(frames=-1), TemporalConfig(frames=17), TemporalConfig(interval_s=-0.1),
                   TemporalConfig(max_gap_s=0.0)):
        with pytest.raises(ConfigError):
            TemporalReference(config)
