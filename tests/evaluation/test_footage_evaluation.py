"""``caustic-ros eval --footage``: real frames measured without truth, next to plain GFTT + LK."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.features import FeatureConfig
from caustic_ros.errors import GeometryError
from caustic_ros.evaluation.feature_metrics import FrameFeatures
from caustic_ros.evaluation.footage_evaluation import (
    FootageEvaluationConfig,
    PlainKltTracker,
    coverage_cells,
    evaluate_footage,
    footage_camera,
    fundamental_inlier_share,
    grid_share,
    track_figures,
)
from caustic_ros.evaluation.stereo_sequences import StereoSequence, stereo_sequence
from caustic_ros.io.camera_model import save_camera_yaml

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The real reef clip lives beside the repository where it exists (never inside it).
REEF_CLIP = REPO_ROOT.parent / "shared" / "real" / "reef_clip"
#: The clip's calibration as its README gives it, at 1280x720.
REEF_INTRINSICS = "829.09,829.09,640,360,0.3622,0.2477"


def _camera(width: int = 640, height: int = 480) -> CameraModel:
    return CameraModel.create(width, height, [500.0, 0, width / 2, 0, 500.0, height / 2, 0, 0, 1])


def test_a_calibration_comes_from_intrinsics_or_a_file_of_the_frames_size(tmp_path: Path) -> None:
    camera = footage_camera(1280, 720, intrinsics="829.09,829.09,640,360,0.3622,0.2477")
    assert camera.K[0, 0] == pytest.approx(829.09) and camera.K[1, 2] == pytest.approx(360.0)
    assert camera.distortion_model == "plumb_bob" and camera.D.tolist() == [0.3622, 0.2477, 0.0, 0.0, 0.0]
    assert footage_camera(1280, 720, intrinsics="800,800,640,360,0.1,0,0,0,0,0.01").distortion_model == \
        "rational_polynomial"
    full = save_camera_yaml(CameraModel.create(1920, 1080, [1243.63, 0, 960, 0, 1243.63, 540, 0, 0, 1]),
                            tmp_path / "gopro.yaml")
    assert footage_camera(1920, 1080, camera_info=full).K[0, 0] == pytest.approx(1243.63)
    with pytest.raises(GeometryError, match="1920x1080 images, the frames are 1280x720 .scale .* by 0.6667"):
        footage_camera(1280, 720, camera_info=full)
    for text in ("829,829,640", "a,b,c,d", "829,0,640,360", "1,1,1,1,1,1,1,1,1,1,1,1,1", "nan,1,1,1"):
        with pytest.raises(GeometryError, match="intrinsics"):
            footage_camera(1280, 720, intrinsics=text)
    with pytest.raises(GeometryError, match="got neither"):
        footage_camera(1280, 720)
    with pytest.raises(GeometryError, match="not both"):
        footage_camera(1920, 1080, camera_info=full, intrinsics="1,1,1,1")


def _two_views(count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of ``count`` points at 2-6 m seen before and after a turn and a step sideways."""
    rng = np.random.default_rng(seed)
    K = _camera().K
    points = np.column_stack([rng.uniform(-2, 2, count), rng.uniform(-1.5, 1.5, count), rng.uniform(2, 6, count)])
    angle = np.radians(3.0)
    rotation = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    moved = points @ rotation.T + np.array([0.2, 0.05, 0.1])

    def project(xyz: np.ndarray) -> np.ndarray:
        uvw = xyz @ K.T
        return uvw[:, :2] / uvw[:, 2:]

    return project(points), project(moved)


def test_the_share_of_tracks_fitting_one_fundamental_matrix_counts_the_tracks_off_it() -> None:
    before, after = _two_views(200, seed=3)
    assert fundamental_inlier_share(before, after) == pytest.approx(1.0)
    wrong = after.copy()
    wrong[:20] += np.random.default_rng(4).uniform(8.0, 20.0, (20, 2)) * np.random.default_rng(5).choice([-1, 1],
                                                                                                       (20, 2))
    assert fundamental_inlier_share(before, wrong) == pytest.approx(0.9, abs=0.02)
    assert fundamental_inlier_share(before[:7], after[:7]) is None


def test_track_figures_give_counts_spread_life_and_epipolar_shares_per_frame_pair() -> None:
    before, after = _two_views(40, seed=6)
    camera = _camera()
    frames = [FrameFeatures.create(0.0, before, np.arange(40)),
              FrameFeatures.create(0.1, after, np.arange(40)),
              FrameFeatures.create(0.2, after[:30], np.arange(100, 130))]  # every track lost: a new set
    figures = track_figures(frames, camera, name="test", rate_hz=10.0)

    assert figures.features_per_frame.tolist() == [40, 40, 30]
    assert (figures.median_features, figures.min_features) == (40.0, 30)
    assert figures.mean_track_life == pytest.approx((40 * 2 + 30 * 1) / 70)
    assert figures.feature_track_life == pytest.approx((40 * 2 * 2 + 30 * 1) / 110)
    assert figures.tracks_per_pair.tolist() == [40, 0]
    assert figures.inlier_shares[0] == pytest.approx(1.0) and np.isnan(figures.inlier_shares[1])
    assert (figures.pairs_scored, figures.worst_inlier_share) == (1, pytest.approx(1.0))
    assert 0.0 < figures.min_grid_share <= figures.mean_grid_share <= 1.0
    report = json.loads(json.dumps(figures.report()))
    assert report["per_pair"]["epipolar_inlier_share"][1] is None


def test_grid_share_and_coverage_cells_say_where_points_and_masks_are() -> None:
    corners = np.array([[1.0, 1.0], [639.0, 479.0], [2.0, 3.0]])
    assert grid_share(corners, 640, 480, 8, 6) == pytest.approx(2 / 48)
    assert grid_share(np.zeros((0, 2)), 640, 480, 8, 6) == 0.0
    flagged = np.zeros((90, 120), bool)
    flagged[:30] = True  # open water at the top, say
    flagged[60:, 80:90] = True  # and a quarter of the bottom-right ninth
    cells = coverage_cells(flagged)
    assert cells.shape == (3, 3)
    assert cells[0].tolist() == [1.0, 1.0, 1.0]
    assert cells[1].tolist() == [0.0, 0.0, 0.0] and cells[2, 2] == pytest.approx(0.25)


def test_the_plain_tracker_keeps_ids_along_a_moving_texture_within_its_budget() -> None:
    texture = cv2.GaussianBlur(np.random.default_rng(7).integers(0, 256, (200, 300), dtype=np.uint8), (5, 5), 1.5)
    tracker = PlainKltTracker(FeatureConfig(max_features=80))
    first = tracker.track(texture[20:140, 20:180], 0.0)
    second = tracker.track(texture[20:140, 22:182], 0.1)  # the view moved 2 px to the right
    assert len(first) == 80 and len(second) <= 80
    _, a, b = np.intersect1d(first.ids, second.ids, return_indices=True)
    assert a.size >= 60
    shift = second.points[b] - first.points[a]
    assert np.median(shift[:, 0]) == pytest.approx(-2.0, abs=0.1) and np.median(shift[:, 1]) == pytest.approx(0.0,
                                                                                                           abs=0.1)


def _write_frames(sequence: StereoSequence, folder: Path) -> Path:
    folder.mkdir()
    for sample in sequence:
        cv2.imwrite(str(folder / f"frame_{sample.index:03d}.png"), sample.left.image)
    return save_camera_yaml(sequence.left_camera, folder.parent / "camera.yaml")


@pytest.mark.slow
def test_eval_footage_reports_masks_and_features_of_rendered_frames_against_the_anchor(
        tmp_path: Path, cli: Callable[..., subprocess.CompletedProcess[str]]) -> None:
    sequence = stereo_sequence("pebbles", seconds=0.6, seed=5, size=(320, 240), speed_mps=0.3, seabed_texels=512)
    calibration = _write_frames(sequence, tmp_path / "frames")
    result = cli("eval", "--footage", str(tmp_path / "frames"), "--camera-info", str(calibration), "--rate", "10",
                 "--json", str(tmp_path / "report.json"), "--examples", str(tmp_path / "examples"))
    assert result.returncode == 0, result.stderr
    assert "tracks fitting one F (1 px), mean" in result.stdout and "GFTT + LK" in result.stdout
    report = json.loads((tmp_path / "report.json").read_text())
    frames = len(sequence)
    assert report["frames"] == frames and report["size"] == [320, 240] and report["rate_hz"] == 10.0
    assert report["replay"]["feature_messages"] == frames and report["replay"]["rejected"] == 0
    coverage = report["mask_coverage"]
    assert len(coverage["per_frame"]) == frames and 0.0 < coverage["mean"] <= coverage["max"] < 1.0
    assert np.array(coverage["per_frame_cells"]).shape == (frames, 3, 3)
    ours, anchor = report["ours"], report["anchor"]
    for figures in (ours, anchor):
        assert figures["features_per_frame_min"] > 0 and len(figures["per_frame"]["features"]) == frames
        assert figures["frame_pairs"] == frames - 1 and figures["frame_pairs_scored"] == frames - 1
        assert 1.0 <= figures["track_life_frames_mean_over_ids"] <= figures["track_life_frames_mean_over_features"]
        assert figures["track_life_frames_mean_over_features"] <= frames
    assert max(anchor["per_frame"]["features"]) <= FeatureConfig().max_features
    # Rendered caustics are strong: the anchor follows their light, the masked features the seabed.
    assert report["anchor_features_on_flagged_pixels"] > 0.05
    assert ours["epipolar_inlier_share_mean"] >= 0.9 > anchor["epipolar_inlier_share_mean"]
    sheet = cv2.imread(str(tmp_path / "examples" / "footage_examples.png"))
    assert sheet is not None and sheet.shape[1] > 4 * 320


def test_eval_footage_refuses_a_folder_without_frames_a_broken_frame_and_no_calibration(
        tmp_path: Path, cli: Callable[..., subprocess.CompletedProcess[str]]) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no frames here")
    broken = tmp_path / "broken"
    broken.mkdir()
    for index in range(3):
        cv2.imwrite(str(broken / f"frame_{index}.png"), np.full((48, 64, 3), 40 * index, np.uint8))
    whole = cv2.imencode(".jpg", np.full((48, 64, 3), 90, np.uint8))[1].tobytes()
    (broken / "frame_3.jpg").write_bytes(whole[: len(whole) // 2])  # a copy cut short
    cases = [
        (["--footage", str(tmp_path / "empty"), "--intrinsics", "50,50,32,24"], "no image files"),
        (["--footage", str(broken), "--intrinsics", "50,50,32,24"], "cannot read image"),
        (["--footage", str(broken)], "footage needs one calibration"),
        (["--footage", str(broken), "--intrinsics", "50,50,32"], "intrinsics must be"),
        (["--footage", str(broken), "--intrinsics", "50,50,32,24", "--features"], "--footage evaluates"),
    ]
    for arguments, message in cases:
        result = cli("eval", *arguments)
        assert result.returncode == 1, (arguments, result.stderr)
        assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr


@pytest.mark.slow
@pytest.mark.skipif(not REEF_CLIP.is_dir(), reason="the real reef clip (../shared/real/reef_clip) is not here")
def test_the_first_frames_of_the_real_reef_clip_give_sane_figures(tmp_path: Path) -> None:
    folder = tmp_path / "reef"
    folder.mkdir()
    for source in sorted(REEF_CLIP.glob("frame_*.jpg"))[:10]:
        (folder / source.name).symlink_to(source)  # linked, never copied
    result = evaluate_footage(FootageEvaluationConfig(folder=folder, intrinsics=REEF_INTRINSICS, rate_hz=30.0,
                                                      examples=2))
    assert result.frames == 10 and (result.camera.width, result.camera.height) == (1280, 720)
    assert result.replay.rejected == 0 and result.feature_messages == 10
    # A calm reef: a few per cent of the frame flagged at most (the tape, highlights), never most of it.
    assert 0.0 < result.coverage.mean < 0.1 and result.coverage.per_cell.shape == (10, 3, 3)
    budget = FeatureConfig().max_features
    for figures in (result.ours, result.anchor):
        assert figures.min_features >= 100 and figures.mean_grid_share >= 0.5
        assert 2.0 < figures.mean_track_life <= 10.0
        assert figures.pairs_scored == 9 and figures.mean_inlier_share >= 0.95
    assert result.anchor.features_per_frame.max() <= budget
    assert 0.0 <= result.anchor_on_mask < 0.1
    assert result.examples is not None and result.examples.shape[0] > 2 * 360
    lines = "\n".join(result.lines())
    assert "mask coverage" in lines and "bottom" in lines and "worst pair" in lines
