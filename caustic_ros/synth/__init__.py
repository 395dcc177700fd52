"""The synthetic caustic world: waves, refraction, seabeds, cameras, datasets and dive bags.

There is no public caustic dataset with exact ground truth, so the project renders a
physically based one (paper Sec. 3 describes how R-CAUSTIC's real masks were made; the
masks here are made the same way from a rendered caustic-free reference).

Main entry points:

- :func:`caustic_ros.synth.scene.sample_scene_config` -- a random scene of a family;
- :func:`caustic_ros.synth.render.render_frame` -- image, reference, mask, depth, pose, K,
  bright-object mask of one camera frame;
- :func:`caustic_ros.synth.dataset.write_image_dataset` -- R-CAUSTIC layout on disk;
- :func:`caustic_ros.synth.dive_bag.write_dive_bag` -- stereo rosbag2/MCAP dive;
- :data:`caustic_ros.synth.seabed.SCENE_FAMILIES` -- the seven scene families (training
  draws from them); :data:`caustic_ros.synth.seabed.EVALUATION_FAMILIES` -- the weak seabed
  with one strong object, for evaluation only;
- :func:`caustic_ros.synth.paths.plan_dive` -- a scene and a survey path (lawnmower, orbit,
  hover, lane) planned together.

Modules: ``waves`` (capillary-gravity FFT surface), ``caustics`` (Snell refraction with
dispersion, ray splatting, sun-disc blur), ``seabed`` (procedural height, albedo and
labels), ``camera`` (pinhole + distortion, stereo rig, trajectory), ``paths`` (survey paths
with rotation and range), ``scene`` (configs),
``render`` (frames), ``ground_truth`` (Sec. 3 masks), ``dataset``, ``dive_bag``.
"""
