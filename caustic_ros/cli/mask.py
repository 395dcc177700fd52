"""``caustic-ros mask IMAGE... --output-dir DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from caustic_ros.errors import CausticError, ConfigError
from caustic_ros.io.image_files import read_image, write_png, write_tiff


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "mask", help="write a caustic mask PNG for each image file",
        description="Segment the caustics of each IMAGE (any file OpenCV reads: PNG, JPEG, TIFF, 8 or 16 bit, "
                    "mono or colour) with the mask stage the live node runs, and write DIR/<stem>_mask.png "
                    "(mono8, the image's size, 255 = caustic; with --probability also "
                    "DIR/<stem>_probability.png, 0..255; with a light-field model, such as the shipped one, "
                    "--gain writes DIR/<stem>_gain.tiff, float32, the light relative to a calm surface, and "
                    "--flatten DIR/<stem>_flattened.png, the image with the caustic light divided out). An image that cannot be read is reported on one line "
                    "and skipped; the exit status is then 1. Example: caustic-ros mask dive/*.jpg "
                    "--output-dir masks/")
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="image files to mask")
    parser.add_argument("--output-dir", required=True, type=Path, metavar="DIR",
                        help="where the masks go (created if missing; inputs are never overwritten)")
    parser.add_argument("--model", default="", help="ONNX model (default: the shipped one)")
    parser.add_argument("--segmenter", default="onnx", choices=("onnx", "threshold"),
                        help="onnx: the segmentation network (default); threshold: the paper's brightness "
                             "baseline")
    parser.add_argument("--threshold", type=float, default=0.5,
                        help="caustic probability at or above which a pixel is masked (default 0.5)")
    parser.add_argument("--margin", type=int, default=0, help="dilate the mask by this many pixels")
    parser.add_argument("--sliding-window", action="store_true", help="128 px tiles, stride 32, averaged")
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads (default 0: its own choice)")
    parser.add_argument("--long-side", type=int, default=None, metavar="PX",
                        help="run the network at this longer image side, 0 = the image's own size "
                             "(default: the mask stage's default, 640)")
    parser.add_argument("--probability", action="store_true", help="also write <stem>_probability.png")
    parser.add_argument("--gain-threshold", type=float, default=None, metavar="T",
                        help="light-field models: caustic where the light is at least 1 + T times that of a calm "
                             "surface (default 0.3)")
    parser.add_argument("--gain", action="store_true", help="also write <stem>_gain.tiff (float32, 1.0 = calm)")
    parser.add_argument("--flatten", action="store_true",
                        help="also write <stem>_flattened.png (the caustic light divided out, the input's depth)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

    if args.output_dir.exists() and not args.output_dir.is_dir():
        msg = f"--output-dir {args.output_dir} is a file, not a directory"
        raise ConfigError(msg)
    processor = MaskProcessor(MaskConfig(segmenter=args.segmenter, model_path=args.model, threads=args.threads,
                                         threshold=args.threshold, margin_px=args.margin,
                                         sliding_window=args.sliding_window,
                                         inference_long_side=(MaskConfig.inference_long_side if args.long_side is None
                                                              else args.long_side),
                                         gain_threshold=(MaskConfig.gain_threshold if args.gain_threshold is None
                                                         else args.gain_threshold),
                                         publish_probability=args.probability, publish_gain=args.gain,
                                         publish_flattened=args.flatten))
    try:
        args.output_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a file, no permission
        msg = f"cannot create --output-dir {args.output_dir}: {exc.strerror or exc}"
        raise ConfigError(msg) from None
    failed = 0
    for path in args.images:
        out = args.output_dir / f"{path.stem}_mask.png"
        try:
            if out.resolve() == path.resolve():
                msg = f"refusing to overwrite the input {path}"
                raise ConfigError(msg)
            result = processor.process(read_image(path))
            written = [(out, result.mask)]
            if result.probability is not None:
                written.append((args.output_dir / f"{path.stem}_probability.png", result.probability))
            if args.gain and result.gain is not None:
                written.append((args.output_dir / f"{path.stem}_gain.tiff", result.gain))
            if result.flattened is not None:
                written.append((args.output_dir / f"{path.stem}_flattened.png", result.flattened))
            for target, array in written:
                if target.resolve() == path.resolve():
                    msg = f"refusing to overwrite the input {path}"
                    raise ConfigError(msg)
                (write_tiff if target.suffix == ".tiff" else write_png)(target, array)
        except CausticError as exc:
            # One bad image does not stop the others; the exit status still says that one failed.
            print(f"caustic-ros mask: error: {exc}", file=sys.stderr)
            failed += 1
            continue
        print(f"{path} -> {out} ({100.0 * (result.mask > 0).mean():.1f} % caustic, {result.seconds * 1e3:.0f} ms)")
    return 1 if failed else 0
