"""caustic_ros: caustic segmentation, masked features, odometry and correction for ROS 2."""

__version__ = "0.1.0"
