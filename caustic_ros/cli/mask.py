"""``caustic-ros mask IMAGE... --output-dir DIR``."""

from __future__ import annotations

import argparse
from pathlib import Path

from caustic_ros.errors import CausticError, ImageEncodingError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("mask", help="write a caustic mask PNG for each image file")
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    parser.add_argument("--output-dir", required=True, type=Path)
    parser.add_argument("--model", default="", help="ONNX model (default: the shipped one)")
    parser.add_argument("--segmenter", default="onnx", choices=("onnx", "threshold"))
    parser.add_argument("--threshold", type=float, default=0.5)
    parser.add_argument("--margin", type=int, default=0, help="dilate the mask by this many pixels")
    parser.add_argument("--sliding-window", action="store_true", help="128 px tiles, stride 32, averaged")
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--long-side", type=int, default=None, metavar="PX",
                        help="run the network at this longer image side, 0 = the image's own size "
                             "(default: the mask stage's default, 640)")
    parser.add_argument("--probability", action="store_true", help="also write <stem>_probability.png")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2

    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

    processor = MaskProcessor(MaskConfig(segmenter=args.segmenter, model_path=args.model, threads=args.threads,
                                         threshold=args.threshold, margin_px=args.margin,
                                         sliding_window=args.sliding_window,
                                         inference_long_side=(MaskConfig.inference_long_side if args.long_side is None
                                                              else args.long_side),
                                         publish_probability=args.probability))
    args.output_dir.mkdir(parents=True, exist_ok=True)
    failed = 0
    for path in args.images:
        try:
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise ImageEncodingError(f"cannot read image {path}")
            result = processor.process(image)
        except CausticError as exc:
            print(f"caustic-ros mask: error: {exc}")
            failed += 1
            continue
        out = args.output_dir / f"{path.stem}_mask.png"
        if out.resolve() == path.resolve():
            print(f"caustic-ros mask: error: refusing to overwrite the input {path}")
            failed += 1
            continue
        cv2.imwrite(str(out), result.mask)
        if result.probability is not None:
            cv2.imwrite(str(args.output_dir / f"{path.stem}_probability.png"), result.probability)
        print(f"{path} -> {out} ({100.0 * (result.mask > 0).mean():.1f} % caustic, {result.seconds * 1e3:.0f} ms)")
    return 1 if failed else 0
