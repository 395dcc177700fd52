"""``caustic-ros synth OUTPUT``: synthetic caustic datasets (R-CAUSTIC layout) and dive bags.

Examples::

    caustic-ros synth data/synth --families sand_ripples,pebbles --count 200 --size 512x384 --split train
    caustic-ros synth bags/demo_dive --bag --compressed --frames 60 --rate 10 --size 640x480
    caustic-ros synth bags/survey --bag --families boulders --path lawnmower --altitude 0.5,1.5 --frames 150
"""

from __future__ import annotations

import argparse
from pathlib import Path

from caustic_ros.cli.sizes import image_size
from caustic_ros.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "synth", help="render synthetic caustic image datasets or dive bags",
        description="Render the synthetic caustic world (wave surface, refracted sunlight, seabed scene families, "
                    "camera, water). Without --bag: an R-CAUSTIC-layout dataset in OUTPUT/SPLIT/: img_<id>.JPG, its "
                    "ground-truth caustic mask gts_<id>.jpg (white = caustic), the caustic-free ref_<id>.png, "
                    "the bright objects bright_<id>.png and manifest.json. With --bag: a rosbag2/MCAP stereo "
                    "dive bag OUTPUT with /stereo/{left,right}/image_raw (or image_raw/compressed), "
                    "camera_info and /ground_truth/odometry (--mono: left only); the rig flies --path at --altitude. "
                    "Examples: caustic-ros synth data/synth --families sand_ripples,pebbles --count 200; caustic-ros "
                    "synth bags/dive --bag --compressed --frames 60 --rate 10; caustic-ros synth bags/survey --bag "
                    "--families boulders --path lawnmower --altitude 0.5,1.5 --frames 150")
    parser.add_argument("output", type=Path, metavar="OUTPUT",
                        help="dataset root (files go to OUTPUT/SPLIT) or, with --bag, the bag directory")
    parser.add_argument("--bag", action="store_true", help="write a rosbag2/MCAP stereo dive bag")
    parser.add_argument("--families", default="", help="comma-separated scene families (default: all); "
                        "with --bag the first one is used, and the evaluation-only weak_seabed (low-contrast sand, "
                        "silt or rock with one strong object) is offered too")
    parser.add_argument("--count", type=int, default=70, help="images in the dataset (families in turn)")
    parser.add_argument("--size", type=image_size, default=None, help="WIDTHxHEIGHT (default 512x384, bags 640x480)")
    parser.add_argument("--seed", type=int, default=0,
                        help="random seed; the same seed renders the same output")
    parser.add_argument("--split", default="train", help="dataset sub-directory")
    parser.add_argument("--frames-per-scene", type=int, default=4, help="dataset frames drawn from each scene")
    parser.add_argument("--jpeg-quality", type=int, default=None, help="JPEG quality (default 92, bags 90)")
    parser.add_argument("--frames", type=int, default=60, help="bag: frames per camera")
    parser.add_argument("--rate", type=float, default=10.0, help="bag: frame rate in Hz")
    parser.add_argument("--compressed", action="store_true", help="bag: image_raw/compressed JPEGs, not raw bgr8")
    parser.add_argument("--mono", action="store_true", help="bag: left camera only")
    parser.add_argument("--path", default="lane", metavar="lane|lawnmower|orbit|hover",
                        help="bag: the path flown: lane (straight, one altitude, a few degrees of wobble), lawnmower "
                             "(legs joined by half-circle turns), orbit (a circle), hover (station keeping with "
                             "a few cm of sway); lawnmower and orbit roll and pitch by up to 10 degrees, hover by 5, "
                             "and change speed by +-50 %% and +-40 %% (default: lane)")
    parser.add_argument("--altitude", type=_altitudes, default=None, metavar="M[,M...]",
                        help="bag: camera height(s) above the mean seabed in metres, 0.3-10, held in turn with smooth "
                             "climbs between them (a lane takes one), each raised to clear the highest rock by "
                             "0.15 m; the water and seabed are sized for them (default: lane at the scene's own "
                             "altitude, lawnmower 0.5,1,1.5, orbit 1.5,3, hover 0.7)")
    parser.add_argument("--ground-truth-masks", action="store_true",
                        help="bag: also write /ground_truth/stereo/<side>/caustic_mask (mono8)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output of this tool")
    parser.set_defaults(func=run)


def _altitudes(text: str) -> tuple[float, ...]:
    """``0.5,1.5`` -> ``(0.5, 1.5)``; anything else is an argparse usage error."""
    try:
        altitudes = tuple(float(item) for item in text.split(","))
    except ValueError:
        altitudes = ()
    if not altitudes:
        msg = f"altitudes must be comma-separated metres, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return altitudes


def run(args: argparse.Namespace) -> int:
    from caustic_ros.synth.seabed import KNOWN_FAMILIES, SCENE_FAMILIES

    # Training data comes only from the training world's families; bags may show the stress seabeds too.
    allowed = KNOWN_FAMILIES if args.bag else SCENE_FAMILIES
    families = tuple(name.strip() for name in args.families.split(",") if name.strip()) or SCENE_FAMILIES
    unknown = [name for name in families if name not in allowed]
    if unknown:
        msg = f"unknown families {', '.join(unknown)}; known: {', '.join(allowed)}"
        raise ConfigError(msg)
    if not args.bag and (args.path != "lane" or args.altitude is not None):
        msg = "--path and --altitude fly a dive bag: give --bag"
        raise ConfigError(msg)
    if args.bag:
        from caustic_ros.synth.dive_bag import write_dive_bag

        summary = write_dive_bag(args.output, seed=args.seed, frames=args.frames, rate_hz=args.rate,
                                 size=args.size or (640, 480), compressed=args.compressed, stereo=not args.mono,
                                 family=families[0] if args.families else "mixed_bright",
                                 jpeg_quality=args.jpeg_quality or 90, ground_truth_masks=args.ground_truth_masks,
                                 overwrite=args.overwrite, flight=args.path, altitudes_m=args.altitude)
        topics = ", ".join(f"{topic} x{count}" for topic, count in summary.topics.items())
        altitudes = ", ".join(f"{altitude:.2f}" for altitude in summary.altitudes_m)
        print(f"{summary.path}: {summary.frames} frames, {summary.bytes_on_disk / 1e6:.1f} MB, "
              f"{summary.scene.family} at {summary.scene.water_depth_m:.2f} m, {summary.flight} at {altitudes} m; "
              f"{topics}")
        return 0
    from caustic_ros.synth.dataset import write_image_dataset

    directory = write_image_dataset(args.output, families=families, count=args.count, size=args.size or (512, 384),
                                    seed=args.seed, split=args.split, frames_per_scene=args.frames_per_scene,
                                    jpeg_quality=args.jpeg_quality or 92, overwrite=args.overwrite)
    print(f"{directory}: {args.count} images of {', '.join(families)}")
    return 0
