# caustic_mask_node for one camera: /camera.
#   caustic_mask_node --ros-args --params-file config/mono_mask.yaml
#   caustic-ros run --params config/mono_mask.yaml
caustic_mask_node:
  ros__parameters:
    # Camera namespaces: <cam>/image_raw in, <cam>/caustic_mask (mono8) out. Read-only.
    cameras: ["/camera"]
    # raw: sensor_msgs/Image on <cam>/image_raw;
    # compressed: sensor_msgs/CompressedImage on <cam>/image_raw/compressed (jpeg/png).
    input_transport: raw
    # onnx: the segmentation network; threshold: the paper's brightness baseline.
    segmenter: onnx
    # Empty: the shipped model caustic_ros/models/caustic_seg.onnx.
    model_path: ""
    # Caustic probability at or above which a pixel is masked, (0, 1).
    threshold: 0.5
    # Grow the caustic mask by this radius in px (0..64) so features stay off caustic borders.
    margin_px: 2
    # onnxruntime intra-op threads; 0 lets onnxruntime choose.
    threads: 0
    # true: 128 px tiles, stride 32, averaged (paper Sec. 4.1.1); slower, finer borders.
    sliding_window: false
    # The network runs on the image resized to this longer side in px (0 = the camera's
    # own size). The shipped model scores best at 640 whatever the camera's resolution,
    # and a 1280x960 camera is masked about 4x faster than at its own size.
    inference_long_side: 640
    # Video models only (a model_path trained with caustic-ros train --arch causticnet_video):
    # the darkest view of up to this many earlier frames of the same camera, registered onto
    # the current one, goes in next to each frame (caustics move, the seabed does not).
    # 0 = every frame on its own, masked by the shipped single-image model. The shipped model
    # is a single-image model and ignores it.
    temporal_frames: 4
    # Least time in s between those earlier frames (caustics need a few tenths of a second to move on).
    temporal_interval_s: 0.25
    # A further resize factor on that working size (0.05..4); 0.5 is about 3x faster.
    inference_scale: 1.0
    # Also publish <cam>/caustic_probability (mono8, 0..255).
    publish_probability: false
    # caustic_white: 255 = caustic (the topic contract); clean_white: 255 = clean.
    mask_polarity: caustic_white
    # Image subscriptions: reliable loses nothing (measured); best_effort only with the
    # shipped Fast DDS profile on both ends. Read-only.
    qos_reliability: reliable
    # Keep-last depth of subscriptions and publishers (1..100). Read-only.
    qos_depth: 5
    # Seconds between /diagnostics messages. Read-only.
    diagnostics_period: 1.0
