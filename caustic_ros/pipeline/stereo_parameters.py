"""Parameters of the stereo nodes (features, odometry, correction): one table, checked once (no rclpy).

``caustic_feature_node`` and ``caustic_odometry_node`` declare the entries of
:data:`STEREO_NODE_PARAMETERS` and build their stages with :func:`stereo_settings`, so that a
params file, ``-p`` and the command line are checked in the same words as the mask stage's
(:mod:`caustic_ros.pipeline.parameter_table`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from caustic_ros.core.correction import CorrectionConfig
from caustic_ros.core.disparity import MATCHING_COSTS, DisparityConfig
from caustic_ros.core.features import DETECTORS, FeatureConfig
from caustic_ros.core.rectification import GEOMETRIES
from caustic_ros.core.stereo_odometry import StereoOdometryConfig
from caustic_ros.errors import ConfigError
from caustic_ros.pipeline.mask_parameters import CAMERAS_DEFAULT, INPUT_TRANSPORTS, QOS_RELIABILITIES, is_camera_name
from caustic_ros.pipeline.correct_stage import CORRECT_CAMERAS, KeyframeSchedule
from caustic_ros.pipeline.parameter_table import ParameterSpec, check_values

STEREO_NODE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("cameras", list(CAMERAS_DEFAULT), "camera namespaces, as caustic_mask_node takes them; where given "
                  "(a params file, -p), the rigs among them: left_camera + right_camera when both are listed, each "
                  "<x>/left with its <x>/right, and every other camera on its own (<cam>/features, no odometry); "
                  "not given: the rig left_camera + right_camera", read_only=True),
    ParameterSpec("left_camera", "/stereo/left", "the rig's left camera namespace (<cam>/image_raw, "
                  "<cam>/caustic_mask and <cam>/camera_info in); a relative name resolves under the node's namespace",
                  read_only=True),
    ParameterSpec("right_camera", "/stereo/right", "the rig's right camera namespace", read_only=True),
    ParameterSpec("rig_namespace", "", "where <rig>/features, <rig>/odometry and <rig>/path go; empty = the cameras' "
                  "common parent (/stereo)", read_only=True),
    ParameterSpec("input_transport", "raw", "raw: <cam>/image_raw; compressed: <cam>/image_raw/compressed",
                  choices=INPUT_TRANSPORTS, read_only=True),
    ParameterSpec("qos_reliability", "auto", "image subscriptions: auto follows what the publishers offer; reliable "
                  "or best_effort force it", choices=QOS_RELIABILITIES, read_only=True),
    ParameterSpec("qos_depth", 10, "keep-last depth of subscriptions and publishers (features: >= 10, so that "
                  "reliable subscribers such as VINS-Fusion connect)", 1, 100, read_only=True),
    ParameterSpec("sync_queue_size", 10, "frames per camera waiting for their stereo partner (message_filters' "
                  "queue size)", 1, 100, read_only=True),
    ParameterSpec("sync_slop_s", 0.01, "largest stamp difference of a left and right image of one pair "
                  "(message_filters' slop)", 0.0, 1.0, read_only=True),
    ParameterSpec("queue_size", 8, "stereo pairs (frames of a single camera) waiting for the stages, per rig; a "
                  "full queue drops its oldest pair, counted (as many as the mask node keeps per camera, so that "
                  "a burst it masks whole also queues whole)", 1, 100, read_only=True),
    ParameterSpec("max_latency_s", 0.5, "a pair received (its later frame) longer ago than this when its turn comes "
                  "is dropped and counted", 0.01, 60.0),
    ParameterSpec("feature_detector", FeatureConfig.detector, "detector of new features", choices=DETECTORS,
                  read_only=True),
    ParameterSpec("max_features", FeatureConfig.max_features, "most features per left image", 10, 5000,
                  read_only=True),
    ParameterSpec("feature_margin_scale", FeatureConfig.margin_scale, "share of a feature's descriptor or KLT "
                  "support that must be free of caustic pixels (1 = all of it)", 0.0, 4.0, read_only=True),
    ParameterSpec("feature_normalise", FeatureConfig.normalise, "divide the image by its local mean before "
                  "detecting and tracking (the light between caustic lines changes too)", read_only=True),
    ParameterSpec("feature_flatten", FeatureConfig.flatten, "with a light-field model: divide its caustic gain out "
                  "of the image before feature_normalise, so tracks follow the seabed where caustics are its "
                  "strongest texture", read_only=True),
    ParameterSpec("publish_features_image", False, "also publish <rig>/features_image (bgr8): the left image with "
                  "its features, filled where they found a stereo match"),
    ParameterSpec("odom_frame", "odom", "frame_id of <rig>/odometry and <rig>/path", read_only=True),
    ParameterSpec("odometry_min_inliers", StereoOdometryConfig.min_inliers, "fewest inliers for a tracked frame",
                  4, 1000, read_only=True),
    ParameterSpec("odometry_max_speed_mps", StereoOdometryConfig.max_speed_mps, "faster motions between frames are "
                  "taken for a lost track, never published as a jump", 0.01, 50.0, read_only=True),
    # The keyframe corrector; the disparity names mean what image_pipeline's disparity node means by them.
    ParameterSpec("keyframe_interval_s", KeyframeSchedule.keyframe_interval_s, "stamps between two corrected "
                  "keyframes", 0.05, 60.0),
    ParameterSpec("correction_min_gap_s", KeyframeSchedule.min_gap_s, "least time between a keyframe and a keyframe "
                  "that fills it (the caustics must have moved)", 0.0, 60.0),
    ParameterSpec("correction_history", KeyframeSchedule.history, "earlier keyframes (pairs) kept to fill from", 1,
                  32),
    ParameterSpec("correct_cameras", KeyframeSchedule.cameras, "left: correct the left camera's keyframes; both: "
                  "both cameras'", choices=CORRECT_CAMERAS),
    ParameterSpec("correction_margin_px", CorrectionConfig.margin_px, "pixels the mask is widened by for correction",
                  0, 32),
    ParameterSpec("correction_min_brightening", CorrectionConfig.min_brightening, "a caustic pixel is replaced only "
                  "where it is this share brighter than its source (0 = every masked pixel)", 0.0, 5.0),
    ParameterSpec("correction_geometry", CorrectionConfig.geometry, "auto: one homography where it explains the pair, "
                  "else rectified; rectified; homography", choices=GEOMETRIES),
    ParameterSpec("correction_max_sources", CorrectionConfig.max_sources, "most earlier keyframes tried per keyframe",
                  1, 16),
    ParameterSpec("disparity_cost", DisparityConfig.cost, "what the matcher compares: rank (rank transform, "
                  "tolerant of the two keyframes' different light), normalised (divided by the local mean), raw",
                  choices=MATCHING_COSTS),
    ParameterSpec("correlation_window_size", DisparityConfig.correlation_window_size, "SGBM block side (odd)", 1, 21),
    ParameterSpec("uniqueness_ratio", DisparityConfig.uniqueness_ratio, "per cent the best disparity's cost must "
                  "beat the second's", 0, 100),
    ParameterSpec("speckle_size", DisparityConfig.speckle_size, "largest disparity blob removed as a speckle, px", 0,
                  10000),
    ParameterSpec("speckle_range", DisparityConfig.speckle_range, "disparity step within one speckle", 0, 64),
    ParameterSpec("disp12_max_diff", DisparityConfig.disp12_max_diff, "largest left/right disagreement, px", 0, 64),
    ParameterSpec("P1", DisparityConfig.p1, "SGBM penalty for a disparity change of 1", 1, 100000),
    ParameterSpec("P2", DisparityConfig.p2, "SGBM penalty for a larger disparity change (> P1)", 2, 400000),
)


#: The entries of :data:`STEREO_NODE_PARAMETERS` that a single camera's features take (the
#: others are about a rig's two views, its odometry or its correction).
SINGLE_CAMERA_PARAMETERS = ("feature_detector", "max_features", "feature_margin_scale", "feature_normalise",
                            "feature_flatten", "publish_features_image")


@dataclasses.dataclass(frozen=True)
class StereoSettings:
    """Validated values of :data:`STEREO_NODE_PARAMETERS`."""

    cameras: tuple[str, ...]
    left_camera: str
    right_camera: str
    rig_namespace: str
    input_transport: str
    qos_reliability: str
    qos_depth: int
    sync_queue_size: int
    sync_slop_s: float
    queue_size: int
    max_latency_s: float
    publish_features_image: bool
    odom_frame: str
    features: FeatureConfig
    odometry: StereoOdometryConfig
    correction: CorrectionConfig
    schedule: KeyframeSchedule


def stereo_settings(values: dict[str, Any]) -> StereoSettings:
    """Check the values and build the stages' configurations.

    Raises:
        ConfigError: the first value that does not fit, in the table's words.
    """
    checked = check_values(STEREO_NODE_PARAMETERS, values)
    # A trailing slash names the same namespace (the params-file reader writes them without).
    checked["cameras"] = tuple(camera.rstrip("/") if camera != "/" else camera for camera in checked["cameras"])
    bad = [camera for camera in checked["cameras"] if not is_camera_name(camera)]
    if not checked["cameras"] or bad or len(set(checked["cameras"])) != len(checked["cameras"]):
        msg = (f"cameras must be distinct camera namespaces like /stereo/left (absolute) or front (relative to the "
               f"node's namespace), got {list(checked['cameras'])}")
        raise ConfigError(msg)
    for name in ("left_camera", "right_camera"):
        if not is_camera_name(checked[name]):
            msg = f"{name} must be a camera namespace like /stereo/left, got {checked[name]!r}"
            raise ConfigError(msg)
    if checked["left_camera"] == checked["right_camera"]:
        msg = f"left_camera and right_camera must differ, got {checked['left_camera']} twice"
        raise ConfigError(msg)
    features = FeatureConfig(detector=checked["feature_detector"], max_features=checked["max_features"],
                             margin_scale=checked["feature_margin_scale"], normalise=checked["feature_normalise"],
                             flatten=checked["feature_flatten"])
    odometry = StereoOdometryConfig(min_inliers=checked["odometry_min_inliers"],
                                    min_landmarks=max(StereoOdometryConfig.min_landmarks,
                                                      checked["odometry_min_inliers"]),
                                    max_speed_mps=checked["odometry_max_speed_mps"])
    disparity = DisparityConfig(correlation_window_size=checked["correlation_window_size"],
                                uniqueness_ratio=checked["uniqueness_ratio"], speckle_size=checked["speckle_size"],
                                speckle_range=checked["speckle_range"], disp12_max_diff=checked["disp12_max_diff"],
                                p1=checked["P1"], p2=checked["P2"], cost=checked["disparity_cost"])
    correction = CorrectionConfig(margin_px=checked["correction_margin_px"],
                                  min_brightening=checked["correction_min_brightening"],
                                  geometry=checked["correction_geometry"],
                                  max_sources=checked["correction_max_sources"], disparity=disparity)
    schedule = KeyframeSchedule(keyframe_interval_s=checked["keyframe_interval_s"],
                                min_gap_s=checked["correction_min_gap_s"], history=checked["correction_history"],
                                cameras=checked["correct_cameras"])
    stage_fields = {"features", "odometry", "correction", "schedule"}
    node_fields = {field.name for field in dataclasses.fields(StereoSettings)} - stage_fields
    return StereoSettings(**{name: checked[name] for name in node_fields}, features=features, odometry=odometry,
                          correction=correction, schedule=schedule)


def default_stereo_values() -> dict[str, Any]:
    return {spec.name: spec.default for spec in STEREO_NODE_PARAMETERS}
