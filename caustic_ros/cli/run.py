"""``caustic-ros run --params FILE.yaml``: every node of the package in one process."""

from __future__ import annotations

import argparse
from pathlib import Path

from caustic_ros.errors import ConfigError



def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", help="run every caustic_ros node live on ROS 2 in one process",
        description="Start the package's stages in one process, live on ROS 2: caustic_mask_node and, with "
                    "features, odometry or correct among --stages, one stereo node running them, fed the masks in "
                    "process (no round trip over topics). "
                    "Everything from --ros-args on goes to ROS, as for any node: "
                    "caustic-ros run --params config/stereo_mask.yaml --ros-args -r __ns:=/rov -p threshold:=0.4")
    parser.add_argument("--params", type=Path, default=None, metavar="FILE.yaml",
                        help="ROS 2 parameter file (see config/stereo_mask.yaml), the same as --ros-args "
                             "--params-file FILE.yaml")
    parser.add_argument("--threads", type=int, default=0, help="executor threads (0: one per CPU)")
    parser.add_argument("--stages", default="masks,features,odometry", metavar="STAGE[,STAGE...]",
                        help="masks (every camera), features, odometry and correct (the stereo rig left_camera + "
                             "right_camera); default: masks,features,odometry")
    parser.set_defaults(func=run, takes_ros_args=True)


def run(args: argparse.Namespace) -> int:
    if args.params is not None and not args.params.is_file():
        msg = f"parameter file not found: {args.params}"
        raise ConfigError(msg)
    from caustic_ros.nodes.dds_profile import apply_fastdds_profile
    from caustic_ros.pipeline.stage_registry import parse_stages

    apply_fastdds_profile()  # before rclpy creates the DDS participant
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    ros_args = ["--ros-args", "--params-file", str(args.params)] if args.params is not None else []
    ros_args += getattr(args, "ros_args", None) or []  # each --ros-args opens a block of its own
    stages = parse_stages(args.stages)
    if "masks" not in stages:
        msg = "run always makes masks (features need them): add masks to --stages"
        raise ConfigError(msg)
    rclpy.init(args=["caustic-ros", *ros_args])
    nodes: list = []
    try:
        from caustic_ros.nodes.mask_node import CausticMaskNode

        masks = CausticMaskNode()
        nodes.append(masks)
        if any(stage in stages for stage in ("features", "odometry", "correct")):
            from caustic_ros.nodes.stereo_node import CausticStereoNode

            # The stereo stages run on the mask node's workers: no more threads than cores compete,
            # and a pair's stages come before the next frames are masked.
            stereo = CausticStereoNode(stages=tuple(s for s in stages if s != "masks"), masks_from_topics=False,
                                       workers=masks)
            masks.result_listeners.append(stereo.offer)
            nodes.append(stereo)
        executor = MultiThreadedExecutor(num_threads=args.threads or None)
        for node in nodes:
            executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # SIGINT or SIGTERM while the nodes were starting: rclpy's context is gone, nothing failed.
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
