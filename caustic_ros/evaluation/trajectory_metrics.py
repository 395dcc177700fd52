"""Trajectory accuracy of a visual odometry against ground truth: ATE, RPE, path length.

The two measures of the TUM RGB-D benchmark (J. Sturm, N. Engelhard, F. Endres,
W. Burgard, D. Cremers, "A Benchmark for the Evaluation of RGB-D SLAM Systems", IROS
2012, Sec. VI):

- absolute trajectory error (ATE): the estimated positions, rigidly aligned to the true
  ones, minus the true ones; a global measure of consistency;
- relative pose error (RPE): the error of the motion over a fixed time ``delta``; a local
  measure of drift, in translation and rotation. :func:`distance_relative_pose_error`
  takes it over a fixed distance of travel instead (evo's ``--delta 1 --delta_unit m
  --all_pairs``, M. Grupp, https://github.com/MichaelGrupp/evo), a drift per metre that
  does not depend on how fast the vehicle flew.

The alignment is Umeyama's least-squares one (S. Umeyama, "Least-squares estimation of
transformation parameters between two point patterns", IEEE TPAMI 13(4), 1991) with the
scale held at 1: a calibrated stereo rig measures metric distances, so a scale error is
an error of the odometry that the evaluation must not absorb.

Poses are ``(4, 4)`` rigid ``world_T_camera`` transforms; estimated and true poses need not
share a world frame (the alignment removes the difference) but must describe the same
camera.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from caustic_ros.errors import ConfigError, GeometryError
from caustic_ros.evaluation.report import format_table

#: Largest stamp difference at which an estimated pose is paired with a true one: under
#: half a frame of a 10 Hz camera, so a pose never pairs with the neighbouring frame.
DEFAULT_MAX_STAMP_DIFFERENCE_S = 0.02
#: Fewest paired poses an alignment is computed from (fewer leave the rotation undetermined).
MIN_ALIGNED_POSES = 3


@dataclasses.dataclass(frozen=True, eq=False)
class StampedPoses:
    """A trajectory: poses with their capture times, in time order.

    Attributes:
        stamps_s: ``(N,) float64`` strictly increasing stamps in seconds.
        poses: ``(N, 4, 4) float64`` rigid world_T_camera transforms.

    Build one with :meth:`create`, which checks and copies the arrays (read-only).
    """

    stamps_s: np.ndarray
    poses: np.ndarray

    @classmethod
    def create(cls, stamps_s: Any, poses: Any) -> StampedPoses:
        """Check and wrap a trajectory.

        Args:
            stamps_s: ``(N,)`` stamps in seconds, strictly increasing.
            poses: ``(N, 4, 4)`` rigid transforms (orthonormal rotation, det +1, last row 0 0 0 1).

        Raises:
            GeometryError: shapes that differ, non-finite values, stamps out of order or
                a pose that is not rigid.
        """
        stamps = np.array(stamps_s, dtype=np.float64).reshape(-1)
        transforms = np.array(poses, dtype=np.float64)
        if transforms.ndim != 3 or transforms.shape[1:] != (4, 4) or transforms.shape[0] != stamps.shape[0]:
            msg = f"expected (N,) stamps and (N, 4, 4) poses, got {stamps.shape} and {transforms.shape}"
            raise GeometryError(msg)
        if not (np.all(np.isfinite(stamps)) and np.all(np.isfinite(transforms))):
            msg = "trajectory holds non-finite stamps or poses"
            raise GeometryError(msg)
        if np.any(np.diff(stamps) <= 0.0):
            msg = "trajectory stamps must be strictly increasing"
            raise GeometryError(msg)
        rotations = transforms[:, :3, :3]
        orthonormal = np.allclose(rotations @ rotations.transpose(0, 2, 1), np.eye(3), atol=1e-6)
        if not orthonormal or np.any(np.linalg.det(rotations) < 0.0) or not np.allclose(transforms[:, 3],
                                                                                          [0.0, 0.0, 0.0, 1.0]):
            msg = "trajectory poses must be rigid 4x4 transforms (rotation and translation)"
            raise GeometryError(msg)
        stamps.setflags(write=False)
        transforms.setflags(write=False)
        return cls(stamps, transforms)

    def __len__(self) -> int:
        return int(self.stamps_s.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """``(N, 3) float64`` camera centres in the world frame."""
        return self.poses[:, :3, 3]


def associate(estimated: StampedPoses, truth: StampedPoses, *,
              max_difference_s: float = DEFAULT_MAX_STAMP_DIFFERENCE_S) -> tuple[np.ndarray, np.ndarray]:
    """Pair estimated poses with true ones by stamp, one to one, closest first (TUM ``associate.py``).

    Args:
        estimated: the odometry's trajectory.
        truth: the ground truth.
        max_difference_s: largest stamp difference of a pair.

    Returns:
        ``(K,) int64`` indices into ``estimated`` and ``(K,) int64`` indices into ``truth``,
        in time order.
    """
    if len(estimated) == 0 or len(truth) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    differences = np.abs(estimated.stamps_s[:, None] - truth.stamps_s[None, :])  # (N_est, N_true)
    candidates = np.argwhere(differences <= max_difference_s)  # (C, 2)
    order = np.argsort(differences[candidates[:, 0], candidates[:, 1]], kind="stable")
    used_estimated: set[int] = set()
    used_truth: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for estimated_index, true_index in candidates[order]:
        if estimated_index in used_estimated or true_index in used_truth:
            continue
        used_estimated.add(int(estimated_index))
        used_truth.add(int(true_index))
        pairs.append((int(estimated_index), int(true_index)))
    pairs.sort()
    if not pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    indices = np.array(pairs, dtype=np.int64)
    return indices[:, 0], indices[:, 1]


def rigid_alignment(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rotation and translation that best map ``source`` points onto ``target`` points.

    Umeyama (1991), Eq. 39-42, with the scale fixed to 1 (equivalently Kabsch): minimises
    ``sum_i ||target_i - (R source_i + t)||^2`` over proper rotations ``R``.

    Args:
        source: ``(N, 3)`` points, e.g. estimated camera centres.
        target: ``(N, 3)`` corresponding points, e.g. true camera centres.

    Returns:
        ``(4, 4) float64`` target_T_source.

    Raises:
        GeometryError: shapes that differ or fewer than :data:`MIN_ALIGNED_POSES` points.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.ndim != 2 or source.shape[1] != 3 or source.shape != target.shape:
        msg = f"expected two (N, 3) point sets, got {source.shape} and {target.shape}"
        raise GeometryError(msg)
    if source.shape[0] < MIN_ALIGNED_POSES:
        msg = f"a rigid alignment needs at least {MIN_ALIGNED_POSES} corresponding points, got {source.shape[0]}"
        raise GeometryError(msg)
    source_mean = source.mean(axis=0)
    target_mean = target.mean(axis=0)
    covariance = (target - target_mean).T @ (source - source_mean) / source.shape[0]  # (3, 3)
    u, _, vt = np.linalg.svd(covariance)
    # A reflection fits mirrored point sets better; the sign flip keeps R a rotation.
    reflection = np.diag([1.0, 1.0, 1.0 if np.linalg.det(u) * np.linalg.det(vt) >= 0.0 else -1.0])
    rotation = u @ reflection @ vt
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = target_mean - rotation @ source_mean
    return transform


def path_length_m(poses: np.ndarray) -> float:
    """Distance travelled along ``(N, 4, 4)`` poses (sum of the steps between camera centres)."""
    positions = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


def rotation_angle_deg(rotations: np.ndarray) -> np.ndarray:
    """``(...,)`` angles in degrees of ``(..., 3, 3)`` rotation matrices."""
    trace = np.trace(rotations, axis1=-2, axis2=-1)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


@dataclasses.dataclass(frozen=True, eq=False)
class AbsoluteTrajectoryError:
    """ATE of one trajectory (Sturm et al. 2012, Eq. 3-4) after rigid alignment without scale.

    Attributes:
        rmse_m: root mean square of the position errors.
        mean_m: mean position error.
        median_m: median position error.
        max_m: largest position error.
        path_length_m: distance the true camera travelled over the paired poses.
        paired_poses: how many estimated poses were paired with true ones.
        alignment: ``(4, 4) float64`` truth_world_T_estimate_world that was applied.
        errors_m: ``(K,) float64`` position error of each paired pose.
    """

    rmse_m: float
    mean_m: float
    median_m: float
    max_m: float
    path_length_m: float
    paired_poses: int
    alignment: np.ndarray
    errors_m: np.ndarray

    @property
    def rmse_percent_of_distance(self) -> float:
        """RMSE as a share of the distance travelled, in %; NaN on a hovering camera."""
        return 100.0 * self.rmse_m / self.path_length_m if self.path_length_m > 1e-9 else float("nan")


def absolute_trajectory_error(estimated: StampedPoses, truth: StampedPoses, *,
                              max_difference_s: float = DEFAULT_MAX_STAMP_DIFFERENCE_S) -> AbsoluteTrajectoryError:
    """ATE of ``estimated`` against ``truth``: positions aligned rigidly (scale 1), then compared.

    Args:
        estimated: the odometry's trajectory.
        truth: the ground truth of the same camera.
        max_difference_s: largest stamp difference at which poses are paired.

    Raises:
        GeometryError: fewer than :data:`MIN_ALIGNED_POSES` poses could be paired.
    """
    estimated_index, true_index = associate(estimated, truth, max_difference_s=max_difference_s)
    if estimated_index.size < MIN_ALIGNED_POSES:
        msg = (f"only {estimated_index.size} estimated poses lie within {max_difference_s:g} s of a true pose; "
               f"the ATE needs at least {MIN_ALIGNED_POSES}")
        raise GeometryError(msg)
    estimated_positions = estimated.positions[estimated_index]  # (K, 3)
    true_positions = truth.positions[true_index]  # (K, 3)
    alignment = rigid_alignment(estimated_positions, true_positions)
    aligned = estimated_positions @ alignment[:3, :3].T + alignment[:3, 3]
    errors = np.linalg.norm(aligned - true_positions, axis=1)
    errors.setflags(write=False)
    alignment.setflags(write=False)
    return AbsoluteTrajectoryError(
        rmse_m=float(np.sqrt(np.mean(errors**2))), mean_m=float(errors.mean()), median_m=float(np.median(errors)),
        max_m=float(errors.max()), path_length_m=path_length_m(truth.poses[true_index]),
        paired_poses=int(errors.size), alignment=alignment, errors_m=errors)


@dataclasses.dataclass(frozen=True)
class RelativePoseError:
    """RPE over a fixed time step (Sturm et al. 2012, Eq. 1-2).

    Attributes:
        delta_s: the time step the motion is compared over.
        pairs: how many pose pairs ``delta_s`` apart were compared.
        translation_rmse_m: RMS of the translation errors of the relative motions.
        translation_mean_m: their mean.
        rotation_rmse_deg: RMS of the rotation angles of the relative motion errors.
        rotation_mean_deg: their mean.
        true_motion_mean_m: mean true distance between the poses of a pair (the scale the
            translation error compares to).
    """

    delta_s: float
    pairs: int
    translation_rmse_m: float
    translation_mean_m: float
    rotation_rmse_deg: float
    rotation_mean_deg: float
    true_motion_mean_m: float

    @property
    def translation_percent(self) -> float:
        """Translation RMSE as a share of the true motion per ``delta_s``, in %; NaN when hovering."""
        if self.true_motion_mean_m <= 1e-9:
            return float("nan")
        return 100.0 * self.translation_rmse_m / self.true_motion_mean_m


def relative_pose_error(estimated: StampedPoses, truth: StampedPoses, *, delta_s: float = 1.0,
                        max_difference_s: float = DEFAULT_MAX_STAMP_DIFFERENCE_S) -> RelativePoseError:
    """RPE of ``estimated`` over time steps of ``delta_s``.

    For every paired pose ``i`` and the paired pose ``j`` whose true stamp is nearest to
    ``t_i + delta_s`` (within ``max_difference_s``), the error is
    ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with ``Q`` true and ``P`` estimated poses; its
    translation norm and rotation angle are reported. No alignment is needed: relative
    motions do not depend on the world frame.

    Raises:
        ConfigError: a non-positive ``delta_s``.
        GeometryError: no pair of poses ``delta_s`` apart.
    """
    if not (np.isfinite(delta_s) and delta_s > 0.0):
        msg = f"the relative pose error needs a time step > 0 s, got {delta_s}"
        raise ConfigError(msg)
    estimated_index, true_index = associate(estimated, truth, max_difference_s=max_difference_s)
    stamps = truth.stamps_s[true_index]  # (K,) increasing
    later = np.searchsorted(stamps, stamps + delta_s)  # (K,) first stamp at or after t + delta
    translation_errors: list[float] = []
    rotation_errors: list[float] = []
    true_motions: list[float] = []
    for first, candidate in enumerate(later):
        # The nearest of the two stamps around t + delta, if close enough.
        options = [k for k in (candidate - 1, candidate) if first < k < stamps.size]
        if not options:
            continue
        second = min(options, key=lambda k: abs(stamps[k] - stamps[first] - delta_s))
        if abs(stamps[second] - stamps[first] - delta_s) > max_difference_s:
            continue
        translation, rotation, travelled_m = _motion_error(truth.poses[true_index[[first, second]]],
                                                          estimated.poses[estimated_index[[first, second]]])
        translation_errors.append(translation)
        rotation_errors.append(rotation)
        true_motions.append(travelled_m)
    if not translation_errors:
        msg = f"no two paired poses lie {delta_s:g} s apart (within {max_difference_s:g} s)"
        raise GeometryError(msg)
    translations = np.array(translation_errors)
    rotations = np.array(rotation_errors)
    return RelativePoseError(
        delta_s=float(delta_s), pairs=int(translations.size),
        translation_rmse_m=float(np.sqrt(np.mean(translations**2))), translation_mean_m=float(translations.mean()),
        rotation_rmse_deg=float(np.sqrt(np.mean(rotations**2))), rotation_mean_deg=float(rotations.mean()),
        true_motion_mean_m=float(np.mean(true_motions)))


#: Distance of travel the per-metre RPE is taken over, and evo's default relative tolerance of it.
RPE_DISTANCE_M = 1.0
RPE_DISTANCE_TOLERANCE = 0.1


@dataclasses.dataclass(frozen=True)
class DistanceRelativePoseError:
    """RPE over a fixed distance of true travel (evo's ``delta_unit`` metres, all pairs).

    Attributes:
        delta_m: the distance of travel the motion is compared over.
        pairs: how many pose pairs that far apart (within the tolerance) were compared.
        translation_rmse_m: RMS of the translation errors of the relative motions.
        rotation_rmse_deg: RMS of the rotation angles of the relative motion errors.
    """

    delta_m: float
    pairs: int
    translation_rmse_m: float
    rotation_rmse_deg: float

    @property
    def translation_percent(self) -> float:
        """Translation RMSE per distance travelled, in %."""
        return 100.0 * self.translation_rmse_m / self.delta_m


def distance_relative_pose_error(estimated: StampedPoses, truth: StampedPoses, *, delta_m: float = RPE_DISTANCE_M,
                                 relative_tolerance: float = RPE_DISTANCE_TOLERANCE,
                                 max_difference_s: float = DEFAULT_MAX_STAMP_DIFFERENCE_S
                                 ) -> DistanceRelativePoseError:
    """RPE of ``estimated`` over ``delta_m`` of travel along the true path, as evo takes it.

    For every paired pose ``i``, the later paired pose ``j`` whose distance along the true
    path from ``i`` is nearest to ``delta_m`` is compared, if that distance is within
    ``relative_tolerance * delta_m`` of it (evo's ``filter_pairs_by_path`` with
    ``all_pairs``); the error is ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` as in
    :func:`relative_pose_error`.

    Raises:
        ConfigError: a non-positive distance or a negative tolerance.
        GeometryError: no pair of poses that far apart (a path shorter than ``delta_m``).
    """
    if not (np.isfinite(delta_m) and delta_m > 0.0 and relative_tolerance >= 0.0):
        msg = f"the per-distance RPE needs a distance > 0 m and a tolerance >= 0, got {delta_m}, {relative_tolerance}"
        raise ConfigError(msg)
    estimated_index, true_index = associate(estimated, truth, max_difference_s=max_difference_s)
    positions = truth.positions[true_index]  # (K, 3)
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])  # (K,)
    tolerance = relative_tolerance * delta_m
    translation_errors: list[float] = []
    rotation_errors: list[float] = []
    for first in range(travelled.size - 1):
        ahead = travelled[first + 1:] - travelled[first]
        second = first + 1 + int(np.argmin(np.abs(ahead - delta_m)))
        if abs(travelled[second] - travelled[first] - delta_m) > tolerance:
            continue
        translation, rotation, _ = _motion_error(truth.poses[true_index[[first, second]]],
                                                 estimated.poses[estimated_index[[first, second]]])
        translation_errors.append(translation)
        rotation_errors.append(rotation)
    if not translation_errors:
        msg = (f"no two paired poses lie {delta_m:g} m of travel apart (within {tolerance:g} m): the true path is "
               f"{float(travelled[-1]) if travelled.size else 0.0:.2f} m")
        raise GeometryError(msg)
    translations, rotations = np.array(translation_errors), np.array(rotation_errors)
    return DistanceRelativePoseError(delta_m=float(delta_m), pairs=int(translations.size),
                                     translation_rmse_m=float(np.sqrt(np.mean(translations**2))),
                                     rotation_rmse_deg=float(np.sqrt(np.mean(rotations**2))))


@dataclasses.dataclass(frozen=True, eq=False)
class TrajectoryEvaluation:
    """ATE and RPE of one estimated trajectory, with printable rows.

    Attributes:
        name: what was evaluated (a sequence, a method).
        estimated_poses: poses the odometry produced.
        true_poses: poses of the ground truth.
        ate: the absolute trajectory error.
        rpe: the relative pose error.
    """

    name: str
    estimated_poses: int
    true_poses: int
    ate: AbsoluteTrajectoryError
    rpe: RelativePoseError

    def table(self) -> tuple[tuple[str, ...], ...]:
        """Header and one row of cells as strings, for a table of several evaluations."""
        header = ("trajectory", "poses", "path m", "ATE RMSE m", "ATE % dist", f"RPE {self.rpe.delta_s:g}s m",
                  "RPE %", "RPE deg")
        row = (self.name, f"{self.ate.paired_poses}/{self.true_poses}", f"{self.ate.path_length_m:.3f}",
               f"{self.ate.rmse_m:.4f}", _number(self.ate.rmse_percent_of_distance, 2),
               f"{self.rpe.translation_rmse_m:.4f}", _number(self.rpe.translation_percent, 2),
               f"{self.rpe.rotation_rmse_deg:.3f}")
        return header, row

    def lines(self) -> tuple[str, ...]:
        """The table as aligned text lines."""
        return format_table(self.table())


def evaluate_trajectory(estimated: StampedPoses, truth: StampedPoses, *, name: str = "odometry",
                        delta_s: float = 1.0,
                        max_difference_s: float = DEFAULT_MAX_STAMP_DIFFERENCE_S) -> TrajectoryEvaluation:
    """ATE (aligned, scale 1) and RPE over ``delta_s`` of ``estimated`` against ``truth``.

    Raises:
        ConfigError: a non-positive ``delta_s``.
        GeometryError: too few paired poses for the alignment or no pair ``delta_s`` apart.
    """
    return TrajectoryEvaluation(
        name=name, estimated_poses=len(estimated), true_poses=len(truth),
        ate=absolute_trajectory_error(estimated, truth, max_difference_s=max_difference_s),
        rpe=relative_pose_error(estimated, truth, delta_s=delta_s, max_difference_s=max_difference_s))


def _number(value: float, decimals: int) -> str:
    return "-" if np.isnan(value) else f"{value:.{decimals}f}"


def _motion_error(true_pair: np.ndarray, estimated_pair: np.ndarray) -> tuple[float, float, float]:
    """RPE of one pair of poses (``(2, 4, 4)`` each, first and second): the translation (m) and
    rotation (deg) of the estimated relative motion against the true one, and the true motion's length."""
    true_motion = np.linalg.inv(true_pair[0]) @ true_pair[1]
    error = np.linalg.inv(true_motion) @ (np.linalg.inv(estimated_pair[0]) @ estimated_pair[1])
    return (float(np.linalg.norm(error[:3, 3])), float(rotation_angle_deg(error[:3, :3])),
            float(np.linalg.norm(true_motion[:3, 3])))
