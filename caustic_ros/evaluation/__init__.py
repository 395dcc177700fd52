"""Evaluation of the perception stages on the synthetic caustic world, with exact ground truth.

Modules:

- ``stereo_sequences``: lazily rendered stereo sequences at 10 Hz (moving or static rig)
  with both cameras' caustic frames, caustic-free references, masks, depth, poses and
  calibration;
- ``trajectory_metrics``: ATE after rigid alignment without scale, RPE, path length
  (Sturm et al., TUM RGB-D benchmark);
- ``feature_metrics``: features on caustic pixels, tracks that break the true epipolar
  geometry, features per frame, track length;
- ``matching_experiment``: the paper's Fig. 2.7 experiment (same pose, caustics seconds
  apart) with the OpenCV baseline;
- ``families``: which seabed families the model never saw (its training metadata);
- ``mask_evaluation``: ``caustic-ros eval`` for the masks (frames, video, cross-family);
- ``stage_runs``, ``held_out_matching``, ``feature_quality``, ``odometry_evaluation``,
  ``stereo_evaluation``: ``caustic-ros eval --features --odometry``, the real stages on
  held-out stereo sequences under caustic-free, unmasked and default conditions;
- ``benchmarks``, ``stage_benchmarks``: ``caustic-ros bench`` for the mask stage and the
  stereo stages;
- ``correction_evaluation``: ``caustic-ros eval --correction`` for the keyframe corrector
  (residual caustic light, band-passed fidelity, untouched pixels, ablations, timing);
- ``reconstruction``: Structure-from-Motion figures with pycolmap (images registered,
  sparse points, reprojection error; the paper's Table 3);
- ``footage_evaluation``: ``caustic-ros eval --footage``, real frames without truth (made into
  a mono bag and replayed) against plain GFTT + LK;
- ``dive_report``: what ``make demo`` shows of a replayed dive (frames, odometry against
  the truth, corrected keyframes);
- ``report``: table formatting for every result's ``lines()``.

Evaluation sits above ``core``, ``synth``, ``io`` and ``pipeline`` and below the CLI; it
imports no ROS.
"""
