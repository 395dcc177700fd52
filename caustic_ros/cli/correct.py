"""``caustic-ros correct IMAGE_A IMAGE_B --output-dir DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

GEOMETRY_CHOICES = ("auto", "rectified", "homography")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "correct", help="replace the caustic pixels of two overlapping images with each other's pixels",
        description="Correct two images of the same seabed taken at different moments (one camera, one size, "
                    "8-bit mono or BGR): each caustic pixel of IMAGE_A gets the colour of the same seabed point "
                    "in IMAGE_B where that is clean, and the other way round. Writes, per image, "
                    "DIR/<stem>_corrected.png (the input's size and channels; only replaced pixels differ), "
                    "DIR/<stem>_correction_mask.png (mono8, 255 = replaced), DIR/<stem>_residual_mask.png "
                    "(mono8, 255 = caustic pixel left unfilled) and, when the pair was rectified, "
                    "DIR/<stem>_disparity.png (colour-mapped disparities on the rectified canvas, for viewing). "
                    "Masks are computed with the mask stage (the shipped model) unless given. A pair that "
                    "cannot be brought to a common geometry is reported on one line, that image gets no files, "
                    "and the exit status is 1. Example: caustic-ros correct dive/0412.png dive/0417.png "
                    "--camera-info camera.yaml --output-dir corrected/")
    parser.add_argument("image_a", type=Path, metavar="IMAGE_A", help="first image")
    parser.add_argument("image_b", type=Path, metavar="IMAGE_B", help="second image, same camera and size")
    parser.add_argument("--output-dir", required=True, type=Path, metavar="DIR",
                        help="where the outputs go (created if missing; inputs are never overwritten)")
    parser.add_argument("--mask-a", type=Path, default=None, metavar="M",
                        help="caustic mask of IMAGE_A (non-zero = caustic; default: segment it)")
    parser.add_argument("--mask-b", type=Path, default=None, metavar="M",
                        help="caustic mask of IMAGE_B (non-zero = caustic; default: segment it)")
    parser.add_argument("--camera-info", type=Path, default=None, metavar="YAML",
                        help="camera_calibration YAML of the camera that took both images (default: uncalibrated)")
    parser.add_argument("--geometry", default="auto", choices=GEOMETRY_CHOICES,
                        help="auto: a homography where it explains the pair, else rectified (default); rectified: "
                             "always rectify and match disparities; homography: one plane")
    parser.add_argument("--model", default="", help="ONNX model for masks not given (default: the shipped one)")
    parser.add_argument("--threshold", type=float, default=0.5,
                        help="caustic probability at or above which a pixel is masked (default 0.5)")
    parser.add_argument("--margin", type=int, default=0, help="dilate computed masks by this many pixels")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from caustic_ros.core.correction import CorrectionConfig
    from caustic_ros.pipeline.correct_files import correct_files
    from caustic_ros.pipeline.mask_processor import MaskConfig

    outcomes = correct_files(args.image_a, args.image_b, args.output_dir, mask_a=args.mask_a, mask_b=args.mask_b,
                             camera_info=args.camera_info,
                             mask_config=MaskConfig(model_path=args.model, threshold=args.threshold,
                                                    margin_px=args.margin),
                             config=CorrectionConfig(geometry=args.geometry))
    for outcome in outcomes:
        if outcome.rejected:
            print(f"caustic-ros correct: error: {outcome.summary()}", file=sys.stderr)
        else:
            print(outcome.summary())
    return 1 if any(outcome.rejected for outcome in outcomes) else 0
