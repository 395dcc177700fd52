"""rclpy's message classes for :func:`caustic_ros.pipeline.output_messages.output_message`."""

from __future__ import annotations

import array
from typing import Any

import builtin_interfaces.msg
import geometry_msgs.msg
import nav_msgs.msg
import numpy as np
import sensor_msgs.msg
import std_msgs.msg
import stereo_msgs.msg

from caustic_ros.pipeline.output_messages import MessageTypes

#: The message packages outputs are built from (imported here, so that package.xml's
#: dependencies can be read off this file).
_PACKAGES = {"builtin_interfaces": builtin_interfaces.msg, "geometry_msgs": geometry_msgs.msg,
             "nav_msgs": nav_msgs.msg, "sensor_msgs": sensor_msgs.msg, "std_msgs": std_msgs.msg,
             "stereo_msgs": stereo_msgs.msg}


def message_class(name: str) -> Any:
    """``"sensor_msgs/msg/Image"`` -> ``sensor_msgs.msg.Image``."""
    package, _, type_name = name.split("/")
    return getattr(_PACKAGES[package], type_name)


def _float32_array(values: np.ndarray) -> array.array:
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    return out


#: rclpy takes ``uint8[]`` fields as bytes and ``float32[]`` ones as ``array.array("f")``.
RCLPY_TYPES = MessageTypes(message_class=message_class, byte_array=bytes, float32_array=_float32_array)
