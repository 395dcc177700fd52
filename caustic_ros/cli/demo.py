"""``caustic-ros demo``: replay the bundled dive bag, write a contact sheet and a summary."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

#: The bundled demo dive, made by ``caustic-ros synth --bag``.
DEMO_BAG = Path(__file__).resolve().parents[2] / "bags" / "demo_dive"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="replay the bundled dive bag with caustic masks")
    parser.add_argument("--bag", type=Path, default=DEMO_BAG, help="input bag (default: bags/demo_dive)")
    parser.add_argument("--output", type=Path, default=Path("out/demo"), help="output folder")
    parser.add_argument("--params", type=Path, default=None, help="ROS 2 parameter file of the mask stage")
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier demo output")
    parser.add_argument("--sheet-frames", type=int, default=4, help="frames on the contact sheet")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    import cv2

    from caustic_ros.core.visualize import (
        contact_sheet,
        disparity_view,
        draw_features,
        gain_image,
        overlay_mask,
        trajectory_plot,
    )
    from caustic_ros.errors import BagError
    from caustic_ros.evaluation.dive_report import corrected_keyframes, odometry_reports, sample_frames
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
    from caustic_ros.pipeline.params import MaskParams, load_mask_params
    from caustic_ros.pipeline.replay import ReplayConfig, TerminalProgress, replay_bag
    from caustic_ros.pipeline.stage_registry import DEFAULT_STAGES, stereo_stage_factory

    if not args.bag.exists():
        raise BagError(f"demo bag not found: {args.bag}")
    params = load_mask_params(args.params, strict=True) if args.params else MaskParams(mask=MaskConfig())
    mask, cameras, transport, stereo = params.mask, params.cameras, params.input_transport or "auto", params.stereo
    if not args.params and MaskProcessor(mask).predicts_gain:
        # The demo shows the light field too; a params file says for itself.
        mask = dataclasses.replace(mask, publish_gain=True, publish_flattened=True)
    output_bag = args.output / f"{args.bag.name}_masked"
    args.output.mkdir(parents=True, exist_ok=True)
    # The params file is read as replay reads it: its cameras and transport describe the live rig.
    config = ReplayConfig(mask=mask, cameras=cameras, require_cameras=False, input_transport=transport,
                          require_transport=False, overwrite=args.overwrite,
                          stereo_stages=stereo_stage_factory((*DEFAULT_STAGES, "correct"), features=stereo.features,
                                                             odometry=stereo.odometry, odom_frame=stereo.odom_frame,
                                                             correction=stereo.correction, schedule=stereo.schedule),
                          stereo_queue_size=stereo.sync_queue_size, stereo_slop_s=stereo.sync_slop_s)
    summary = replay_bag(args.bag, output_bag, config=config, progress=TerminalProgress(sys.stderr))
    print(summary.one_line())
    for rig, record in summary.stereo.items():
        features = record.get("features") or {}
        if features.get("features_per_frame_median") is not None:
            print(f"{rig}/features: {features['features_per_frame_median']:.0f} features per frame (median), "
                  f"{100 * features['stereo_matched_share']:.0f} % with a stereo match")

    samples = sample_frames(output_bag, args.sheet_frames)
    light_field = bool(samples) and all(s.gain is not None and s.flattened is not None for s in samples)
    rows = [[s.image, s.mask, overlay_mask(s.image, s.mask), draw_features(s.image, s.features,
                                                                         matched=s.stereo_matched)]
            + ([gain_image(s.gain), s.flattened] if light_field else [])
            for s in samples]
    sheet_path = args.output / "contact_sheet.png"
    if rows:
        cv2.imwrite(str(sheet_path), contact_sheet(rows, titles=["image", "caustic mask", "overlay",
                                                                 "features (filled: stereo)"]
                                                   + (["caustic gain (grey = calm)", "flattened"]
                                                      if light_field else [])))
    keyframes = corrected_keyframes(output_bag, args.sheet_frames)
    correction_path = args.output / "correction_sheet.png"
    if keyframes:
        cv2.imwrite(str(correction_path), contact_sheet(
            [[k.image, overlay_mask(k.image, k.mask), k.corrected, overlay_mask(k.corrected, k.replaced),
              disparity_view(k.disparity, k.image.shape)] for k in keyframes],
            titles=["keyframe", "caustic mask", "corrected", "replaced pixels", "disparity (rectified)"]))
    for rig, record in summary.stereo.items():
        correct = record.get("correct") or {}
        if correct.get("corrected"):
            unfilled = correct["unfilled_share"]
            print(f"{rig}: {correct['corrected']} of {correct['keyframes']} keyframes corrected, "
                  f"{correct['replaced_px']} pixels replaced"
                  + (f", {100 * unfilled:.0f} % of caustic pixels left unfilled" if unfilled is not None else ""))
    reports = odometry_reports(output_bag)
    plot_path = args.output / "odometry.png"
    for report in reports:
        for line in report.lines():
            print(line)
    if reports:
        estimated, truth = reports[0].aligned_positions()
        paths = {"ground truth": truth[:, :2]} if truth is not None else {}
        paths["estimated (aligned)"] = estimated[:, :2]
        cv2.imwrite(str(plot_path), trajectory_plot(paths, title=f"{reports[0].topic}, top view"))
        (args.output / "odometry.json").write_text(json.dumps([r.to_dict() for r in reports], indent=2) + "\n")
    print(f"demo: bag {output_bag}\n      contact sheet {sheet_path}"
          + (f"\n      correction sheet {correction_path}" if keyframes else "")
          + (f"\n      odometry plot {plot_path}" if reports else "") + f"\n      summary {summary.summary_path}")
    return 0
