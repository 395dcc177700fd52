"""Readers of caustic segmentation datasets on disk (numpy/cv2 only, no ROS, no torch)."""
