"""Launch caustic_mask_node, caustic_feature_node, caustic_odometry_node and, with ``correct:=true``,
caustic_corrector_node (a ROS 2 install with launch_ros).

    ros2 launch caustic_ros caustic_ros.launch.py namespace:=rov params:=/path/to/stereo_mask.yaml use_sim_time:=true

The nodes form the chain masks -> features -> odometry over topics (``<cam>/caustic_mask``,
``/stereo/features``), the corrector beside them on the masks; ``caustic-ros run`` is the
same chain in one process. Arguments: ``namespace`` (default none: the nodes' topics resolve
as they are written), ``params`` (a parameter file, default the installed
``config/stereo_mask.yaml``; keyed ``/**:`` it applies whatever the namespace and node name),
``use_sim_time`` (default false; it wins over a ``use_sim_time`` in the file) and
``correct`` (default false: the corrector costs about half a second per keyframe).

The Fast DDS profile is left to the node: it uses ``config/fastdds_profile.xml`` unless
``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``FASTDDS_DEFAULT_PROFILES_FILE`` is already set
(or ``CAUSTIC_ROS_FASTDDS_PROFILE=none``). To give the same profile to a camera driver,
export ``FASTRTPS_DEFAULT_PROFILES_FILE`` yourself before launching both.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory("caustic_ros")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the nodes (relative camera names resolve under it)"),
        DeclareLaunchArgument("params", default_value=os.path.join(share, "config", "stereo_mask.yaml"),
                              description="ROS 2 parameter file of the nodes (keyed /**)"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="use the /clock topic (bag playback, simulation) as the node's time"),
        DeclareLaunchArgument("correct", default_value="false",
                              description="also start caustic_corrector_node (corrected keyframes)"),
        *[Node(
            package="caustic_ros",
            executable=executable,
            namespace=LaunchConfiguration("namespace"),
            parameters=[
                LaunchConfiguration("params"),
                {"use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)},
            ],
            output="screen",
            condition=IfCondition(LaunchConfiguration("correct")) if executable == "caustic_corrector_node" else None,
        ) for executable in ("caustic_mask_node", "caustic_feature_node", "caustic_odometry_node",
                             "caustic_corrector_node")],
    ])
