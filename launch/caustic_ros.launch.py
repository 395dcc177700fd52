"""Launch caustic_mask_node with a parameter file (ROS 2 installs with launch_ros).

    ros2 launch caustic_ros caustic_ros.launch.py params:=/path/to/stereo_mask.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("caustic_ros")
    return LaunchDescription([
        DeclareLaunchArgument("params", default_value=os.path.join(share, "config", "stereo_mask.yaml"),
                              description="ROS 2 parameter file for caustic_mask_node"),
        # The same transport profile the node would pick itself; set here so that every
        # node of this launch (camera drivers included) shares it.
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE",
                               os.path.join(share, "config", "fastdds_profile.xml")),
        Node(
            package="caustic_ros",
            executable="caustic_mask_node",
            name="caustic_mask_node",
            parameters=[LaunchConfiguration("params")],
            output="screen",
        ),
    ])
