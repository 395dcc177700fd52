# One camera, /camera: caustic_mask_node's masks and caustic_feature_node's /camera/features
# (VINS-Fusion's layout, camera_id 0, point channels zero: what VINS-Mono, OpenVINS and
# ORB-SLAM3's monocular front ends read). A camera without a stereo partner gets no odometry.
#   caustic_mask_node --ros-args --params-file config/mono_mask.yaml
#   caustic_feature_node --ros-args --params-file config/mono_mask.yaml
#   caustic-ros run --params config/mono_mask.yaml                  # masks and features, one process
#   caustic-ros run --params config/mono_mask.yaml --ros-args -r __ns:=/rov -p "cameras:=[front]"
#   caustic-ros replay my_dive/ --output my_dive_masked/ --params config/mono_mask.yaml
/**:  # any node name and namespace (-r __ns:=/rov, -r __node:=...)
  ros__parameters:
    # Camera namespaces: <cam>/image_raw in, <cam>/caustic_mask (mono8) out. Read-only.
    # Absolute names stay as they are; relative ones (front) resolve under the node's
    # namespace (/rov/front under -r __ns:=/rov). caustic_feature_node takes the same list:
    # a <x>/left with its <x>/right is a stereo rig, every other camera gets <cam>/features
    # on its own.
    cameras: ["/camera"]
    # raw: sensor_msgs/Image on <cam>/image_raw;
    # compressed: sensor_msgs/CompressedImage on <cam>/image_raw/compressed (jpeg/png).
    input_transport: raw
    # Also publish <cam>/caustic_mask/compressed (CompressedImage, png), as image_transport
    # would, for tethers with little bandwidth.
    publish_compressed_mask: false
    # onnx: the segmentation network; threshold: the paper's brightness baseline.
    segmenter: onnx
    # Empty: the shipped model caustic_ros/models/caustic_seg.onnx.
    model_path: ""
    # Caustic probability at or above which a pixel is masked, [0.01, 0.99].
    threshold: 0.5
    # Grow the caustic mask by this radius in px (0..64) so features stay off caustic borders.
    margin_px: 2
    # onnxruntime intra-op threads per inference; 0: the cores this process may use, shared
    # among the node's mask workers (one each for a stereo pair on 2 cores).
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
    # Light-field models (the shipped one): a pixel is caustic where the waves give it at
    # least 1 + this times the light of a calm surface (0.3: 1.3x). Mask-only models ignore it.
    gain_threshold: 0.3
    # Also publish <cam>/caustic_probability (mono8, 0..255; for a light-field model the
    # mask confidence, 128 at the gain threshold).
    publish_probability: false
    # Light-field models: also publish <cam>/caustic_gain (32FC1, 1.0 = calm light) and
    # <cam>/image_flattened (the frame with the caustic light divided out, camera encoding).
    publish_gain: false
    publish_flattened: false
    # caustic_white: 255 = caustic (the topic contract); clean_white: 255 = clean.
    mask_polarity: caustic_white
    # Image subscriptions. auto: reliable where every publisher of the topic is reliable,
    # best effort where one is not (sensor-data drivers), followed as publishers come and go;
    # reliable / best_effort force it. A per-topic override wins:
    #   qos_overrides./stereo/left/image_raw.subscription.reliability: best_effort
    # Read-only.
    qos_reliability: auto
    # Keep-last depth of subscriptions and publishers (1..100): a second of a 10 Hz camera, so
    # that frames the node takes late are dropped and counted rather than lost unseen. Read-only.
    qos_depth: 10
    # Frames waiting per camera for the mask stage (1..100); a full queue drops its oldest.
    # 1 keeps only the newest frame. Read-only.
    queue_size: 8
    # A frame that waited longer than this (s) for the mask stage is dropped and counted.
    max_latency_s: 0.5
    # Threads that mask frames: each camera's frames one at a time and in order, cameras side
    # by side (a stereo pair's two frames at once). 0 = one per camera, at most the cores.
    # Under caustic-ros run they also run the stereo stages on the pairs they complete.
    # Read-only.
    workers: 0
    # Seconds between /diagnostics messages. Read-only.
    diagnostics_period: 1.0
    # --- features of the camera (caustic_feature_node; caustic-ros run) ---
    # Detector of new features: shi_tomasi (tracked by KLT, measured best), brisk, orb, sift, akaze.
    feature_detector: shi_tomasi
    # Most features per image, spread over an 8x6 grid.
    max_features: 250
    # Share of a feature's KLT window or descriptor support that must be free of caustic pixels.
    feature_margin_scale: 1.0
    # Divide the image by its local mean first (the light between caustic lines changes too).
    feature_normalise: true
    # With a light-field model (the shipped one): divide its caustic gain out first, then normalise.
    feature_flatten: true
    # Also publish <cam>/features_image (bgr8) with the features drawn.
    publish_features_image: false
