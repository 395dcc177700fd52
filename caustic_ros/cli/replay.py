"""``caustic-ros replay INPUT --output OUTPUT [--params FILE.yaml] [--images TOPIC,...]``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay", help="copy a recorded bag and add a caustic mask for every camera frame",
        description="Copy every message of INPUT unchanged into a new rosbag2 MCAP directory OUTPUT and add "
                    "<cam>/caustic_mask (and optionally <cam>/caustic_probability) for every camera frame, "
                    "stamped with the source image's header and log time. Cameras are the <cam>/image_raw "
                    "and <cam>/image_raw/compressed topics of the bag, or --images names image topics of any "
                    "name. Writes OUTPUT/replay_summary.json. Example: caustic-ros replay dive/ --output "
                    "dive_masked/ --params config/stereo_mask.yaml")
    parser.add_argument("input", type=Path, metavar="INPUT", help="rosbag2 directory, .mcap, .db3 or ROS 1 .bag")
    parser.add_argument("--output", required=True, type=Path, help="new rosbag2 directory (MCAP storage)")
    parser.add_argument("--params", type=Path, metavar="FILE.yaml",
                        help="ROS 2 parameter file of caustic_mask_node (the live node's; its /** and "
                             "caustic_mask_node sections are read, an unknown parameter name is an error)")
    parser.add_argument("--cameras", nargs="+", metavar="CAM",
                        help="camera namespaces to mask, each must be in the bag (default: the params file's, "
                             "those the bag holds, else every <cam>/image_raw[/compressed] camera in the bag)")
    parser.add_argument("--images", action="append", metavar="TOPIC[,TOPIC...]",
                        help="image topics to mask instead (sensor_msgs/Image or CompressedImage, any name); "
                             "outputs go to each topic's namespace: /front/image_rect and "
                             "/front/image_rect/compressed -> /front/caustic_mask, /image -> /caustic_mask")
    parser.add_argument("--input-transport", choices=("auto", "raw", "compressed"),
                        help="which image topic to read per camera (default: the params file's, else auto: "
                             "image_raw where recorded, else image_raw/compressed)")
    parser.add_argument("--segmenter", choices=("onnx", "threshold"), help="overrides the params file")
    parser.add_argument("--model", help="ONNX model path; overrides the params file")
    parser.add_argument("--threshold", type=float, help="probability threshold; overrides the params file")
    parser.add_argument("--margin", type=int, help="dilate masks by this many pixels; overrides the params file")
    parser.add_argument("--threads", type=int, help="onnxruntime threads; overrides the params file")
    parser.add_argument("--long-side", type=int, metavar="PX",
                        help="run the network at this longer image side, 0 = the image's own size; overrides "
                             "the params file")
    parser.add_argument("--temporal-frames", type=int, metavar="N",
                        help="video models: earlier frames in each camera's temporal reference, 0 = each frame "
                             "on its own, by the single-image model; overrides the params file")
    parser.add_argument("--probability", action="store_true", help="also write <cam>/caustic_probability")
    parser.add_argument("--gain-threshold", type=float, metavar="T",
                        help="light-field models: caustic where the light is at least 1 + T times that of a calm "
                             "surface; overrides the params file")
    parser.add_argument("--gain", action="store_true",
                        help="light-field models: also write <cam>/caustic_gain (32FC1, 1.0 = calm light)")
    parser.add_argument("--flatten", action="store_true",
                        help="light-field models: also write <cam>/image_flattened (the caustic light divided out)")
    parser.add_argument("--stages", default="masks,features,odometry", metavar="STAGE[,STAGE...]",
                        help="what to make: masks (every camera), features and odometry (every stereo pair "
                             "<rig>/left + <rig>/right, written to <rig>/features, <rig>/odometry, <rig>/path), "
                             "correct (keyframes every keyframe_interval_s: <cam>/image_corrected, "
                             "image_rect_corrected, correction_mask, residual_mask, keyframe_disparity); "
                             "default: masks,features,odometry")
    parser.add_argument("--workers", type=int, default=2,
                        help="frames decoded and masked side by side while the bag is written (0: all in one "
                             "thread); without --threads each gets cores/workers onnxruntime threads")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    parser.add_argument("--no-compression", action="store_true", help="store uncompressed MCAP chunks")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, only warnings and the summary line")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from caustic_ros.errors import ConfigError
    from caustic_ros.pipeline.mask_processor import MaskConfig
    from caustic_ros.pipeline.params import MaskParams, load_mask_params
    from caustic_ros.pipeline.replay import ReplayConfig, TerminalProgress, replay_bag
    from caustic_ros.pipeline.stage_registry import parse_stages, stereo_stage_factory

    images = tuple(topic.strip() for option in args.images or () for topic in option.split(",") if topic.strip())
    if args.images is not None and not images:
        msg = "--images needs at least one topic"
        raise ConfigError(msg)
    if images and (args.cameras or args.input_transport):
        msg = "--images picks the image topics itself (their types decide raw or compressed): drop " + (
            "--cameras" if args.cameras else "--input-transport")
        raise ConfigError(msg)
    mask = MaskConfig()
    stereo = MaskParams(mask=mask).stereo
    cameras: tuple[str, ...] = ()
    transport = "auto"
    if args.params is not None:
        # Strict: a misspelt name would otherwise replay a whole dive with the default value.
        params = load_mask_params(args.params, strict=True)
        mask, cameras, transport = params.mask, params.cameras, params.input_transport or "auto"
        stereo = params.stereo
    overrides = {"segmenter": args.segmenter, "model_path": args.model, "threshold": args.threshold,
                 "margin_px": args.margin, "threads": args.threads,
                 "inference_long_side": args.long_side, "temporal_frames": args.temporal_frames,
                 "publish_probability": args.probability or None, "gain_threshold": args.gain_threshold,
                 "publish_gain": args.gain or None, "publish_flattened": args.flatten or None}
    mask = dataclasses.replace(mask, **{key: value for key, value in overrides.items() if value is not None})
    # Cameras named on the command line must all be there; a params file's may describe a bigger rig.
    require_cameras = bool(args.cameras)
    if args.cameras:
        cameras = tuple(args.cameras)
    if images:
        cameras, transport = (), "auto"
    if args.input_transport:
        transport = args.input_transport
    if not 0 <= args.workers <= 16:
        msg = f"--workers must be in 0..16, got {args.workers}"
        raise ConfigError(msg)
    stages = parse_stages(args.stages)
    if "masks" not in stages:
        msg = "replay always makes masks (features need them): add masks to --stages"
        raise ConfigError(msg)
    config = ReplayConfig(mask=mask, cameras=cameras, require_cameras=require_cameras, images=images,
                          stereo_stages=stereo_stage_factory(stages, features=stereo.features,
                                                             odometry=stereo.odometry, odom_frame=stereo.odom_frame,
                                                             correction=stereo.correction, schedule=stereo.schedule),
                          stereo_queue_size=stereo.sync_queue_size, stereo_slop_s=stereo.sync_slop_s,
                          require_transport=bool(args.input_transport),
                          input_transport=transport, overwrite=args.overwrite, compress=not args.no_compression,
                          workers=args.workers)
    progress = TerminalProgress(sys.stderr, quiet=args.quiet)
    summary = replay_bag(args.input, args.output, config=config, progress=progress)
    print(summary.one_line())
    print(f"summary: {summary.summary_path}")
    return 0
