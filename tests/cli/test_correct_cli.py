"""``caustic-ros correct`` on two rendered frames of one seabed half a second apart, as a user runs it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.evaluation.stereo_sequences import stereo_sequence
from caustic_ros.io.camera_model import save_camera_yaml

pytestmark = pytest.mark.slow

SIZE = (320, 240)


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> dict:
    """Frames 10 and 5 of a gliding pebble sequence: images, ground-truth masks, references, calibration."""
    folder = tmp_path_factory.mktemp("pair")
    sequence = stereo_sequence("pebbles", seconds=1.0, seed=3, rate_hz=10.0, size=SIZE, seabed_texels=512)
    files: dict = {"dir": folder, "frames": {}}
    for name, index in (("a", 10), ("b", 5)):
        frame = sequence.left_frame(index)
        cv2.imwrite(str(folder / f"{name}.png"), frame.image)
        cv2.imwrite(str(folder / f"{name}_mask.png"), frame.mask)
        files[name], files[f"mask_{name}"] = folder / f"{name}.png", folder / f"{name}_mask.png"
        files["frames"][name] = frame
    files["camera"] = save_camera_yaml(sequence.left_camera, folder / "camera.yaml")
    return files


def read(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None, path
    return image


def bright_share(image: np.ndarray, reference: np.ndarray, mask: np.ndarray) -> float:
    """Share of caustic pixels brighter than the caustic-free reference by a quarter."""
    grey = image.astype(np.float32).mean(axis=2)
    calm = reference.astype(np.float32).mean(axis=2)
    return float((grey[mask] > 1.25 * calm[mask]).mean())


def check_outputs(pair: dict, out: Path, *, disparity: bool | None) -> None:
    """``disparity``: whether a disparity view must (True) or must not (False) be written; None: either."""
    for name in ("a", "b"):
        frame = pair["frames"][name]
        corrected = read(out / f"{name}_corrected.png")
        replaced = read(out / f"{name}_correction_mask.png")
        residual = read(out / f"{name}_residual_mask.png")
        assert corrected.shape == frame.image.shape and corrected.dtype == np.uint8
        for mono in (replaced, residual):
            assert mono.shape == frame.image.shape[:2] and set(np.unique(mono)) <= {0, 255}
        kept = replaced == 0
        assert np.array_equal(corrected[kept], frame.image[kept])  # bit-identical outside the correction mask
        assert not np.array_equal(corrected, frame.image)
        caustic = frame.mask > 0
        before, after = (bright_share(image, frame.reference, caustic) for image in (frame.image, corrected))
        assert after < 0.6 * before, (name, before, after)
        if disparity is not None:
            assert (out / f"{name}_disparity.png").exists() == disparity
        if (out / f"{name}_disparity.png").exists():
            assert read(out / f"{name}_disparity.png").ndim == 3


def test_correct_with_given_masks_replaces_only_caustic_pixels_and_brings_them_nearer_the_seabed(cli, pair, tmp_path):
    inputs = [pair[key].read_bytes() for key in ("a", "b", "mask_a", "mask_b", "camera")]
    out = tmp_path / "out" / "nested"
    result = cli("correct", str(pair["a"]), str(pair["b"]), "--output-dir", str(out), "--mask-a", str(pair["mask_a"]),
                 "--mask-b", str(pair["mask_b"]), "--camera-info", str(pair["camera"]))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 2 and result.stderr == ""
    for line, name, other in zip(lines, "ab", "ba"):
        assert line.startswith(f"{pair[name]} -> {out / f'{name}_corrected.png'}: "), line
        assert "pixels replaced" in line and "caustic pixels left unfilled" in line
        # Which geometry "auto" picks depends on how flat the rendered seabed looks to the matches.
        assert ("calibrated homography geometry" in line or "calibrated rectified geometry" in line)
        assert line.endswith(f"from {other}.png")
    check_outputs(pair, out, disparity=None)
    assert [pair[key].read_bytes() for key in ("a", "b", "mask_a", "mask_b", "camera")] == inputs


def test_correct_rectified_writes_disparities(cli, pair, tmp_path):
    result = cli("correct", str(pair["a"]), str(pair["b"]), "--output-dir", str(tmp_path), "--mask-a",
                 str(pair["mask_a"]), "--mask-b", str(pair["mask_b"]), "--camera-info", str(pair["camera"]),
                 "--geometry", "rectified")
    assert result.returncode == 0, result.stderr
    assert all("calibrated rectified geometry" in line for line in result.stdout.splitlines())
    check_outputs(pair, tmp_path, disparity=True)


def test_correct_without_masks_segments_with_the_shipped_model(cli, pair, tmp_path):
    result = cli("correct", str(pair["a"]), str(pair["b"]), "--output-dir", str(tmp_path),
                 "--camera-info", str(pair["camera"]))
    assert result.returncode == 0, result.stderr
    assert len(result.stdout.splitlines()) == 2
    check_outputs(pair, tmp_path, disparity=None)


def test_a_pair_without_common_geometry_is_one_line_per_image_exit_1_and_no_files(cli, pair, tmp_path):
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((SIZE[1], SIZE[0], 3), 90, np.uint8))
    empty = tmp_path / "empty_mask.png"
    cv2.imwrite(str(empty), np.zeros((SIZE[1], SIZE[0]), np.uint8))
    out = tmp_path / "out"
    result = cli("correct", str(pair["a"]), str(flat), "--output-dir", str(out), "--mask-a", str(pair["mask_a"]),
                 "--mask-b", str(empty))
    assert result.returncode == 1 and result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 2, result.stderr
    assert lines[0].startswith(f"caustic-ros correct: error: {pair['a']}: not corrected from flat.png, nothing "
                               "written: ")
    assert lines[1].startswith(f"caustic-ros correct: error: {flat}: not corrected from a.png, nothing written: ")
    assert "Traceback" not in result.stderr
    assert not out.exists()


@pytest.mark.parametrize("case", ["missing image", "not an image", "sizes differ", "mask size", "output is a file",
                                  "camera size", "same stem", "16-bit image"])
def test_bad_inputs_are_one_error_line_and_write_nothing(cli, pair, tmp_path, case):
    a, b, mask_a = str(pair["a"]), str(pair["b"]), str(pair["mask_a"])
    out = tmp_path / "out"
    extra: list[str] = []
    if case == "missing image":
        b, says = str(tmp_path / "missing.png"), "no such file"
    elif case == "not an image":
        (tmp_path / "bad.png").write_bytes(b"not an image")
        b, says = str(tmp_path / "bad.png"), "not an image OpenCV can decode"
    elif case == "sizes differ":
        cv2.imwrite(str(tmp_path / "small.png"), read(pair["b"])[:200, :300])
        b, says = str(tmp_path / "small.png"), "320x240"
    elif case == "mask size":
        cv2.imwrite(str(tmp_path / "small_mask.png"), read(pair["mask_a"])[:100])
        mask_a, says = str(tmp_path / "small_mask.png"), "320x100"
    elif case == "output is a file":
        out.write_text("a file")
        says = "is a file, not a directory"
    elif case == "camera size":
        text = pair["camera"].read_text().replace("image_width: 320", "image_width: 640")
        (tmp_path / "wide.yaml").write_text(text)
        extra, says = ["--camera-info", str(tmp_path / "wide.yaml")], "640x240"
    elif case == "same stem":
        (tmp_path / "b").mkdir()
        (tmp_path / "b" / "a.png").write_bytes(pair["b"].read_bytes())
        b, says = str(tmp_path / "b" / "a.png"), "same stem"
    else:
        cv2.imwrite(str(tmp_path / "deep.png"), read(pair["b"]).astype(np.uint16) * 257)
        b, says = str(tmp_path / "deep.png"), "16-bit"
    result = cli("correct", a, b, "--output-dir", str(out), "--mask-a", mask_a, "--mask-b", str(pair["mask_b"]), *extra)
    assert result.returncode == 1 and result.stdout == ""
    assert len(result.stderr.splitlines()) == 1, result.stderr
    assert result.stderr.startswith("caustic-ros correct: error:") and says in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert out.is_file() if case == "output is a file" else not out.exists()


def test_an_output_that_would_overwrite_an_input_is_refused(cli, pair, tmp_path):
    image = tmp_path / "x.png"
    image.write_bytes(pair["a"].read_bytes())
    mask = tmp_path / "x_corrected.png"  # where x's corrected image would go
    mask.write_bytes(pair["mask_a"].read_bytes())
    before = mask.read_bytes()
    result = cli("correct", str(image), str(pair["b"]), "--output-dir", str(tmp_path), "--mask-a", str(mask))
    assert result.returncode == 1 and f"refusing to overwrite the input {mask}" in result.stderr
    assert len(result.stderr.splitlines()) == 1 and mask.read_bytes() == before
