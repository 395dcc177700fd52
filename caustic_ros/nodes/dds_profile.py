"""Point Fast DDS at the shipped transport profile before rclpy starts.

Fast DDS reads its XML profile once, when the first participant is created (during
``rclpy.init``), from ``FASTRTPS_DEFAULT_PROFILES_FILE`` (Fast DDS 2.x, ROS 2 Jazzy) or
``FASTDDS_DEFAULT_PROFILES_FILE`` (Fast DDS 3.x). :func:`apply_fastdds_profile` sets
both to ``config/fastdds_profile.xml`` unless the user already chose a profile.

``CAUSTIC_ROS_FASTDDS_PROFILE`` overrides the choice: a path to another XML file, or
``none`` to leave Fast DDS at its built-in transports.
"""

from __future__ import annotations

import os
from pathlib import Path

from caustic_ros.errors import ConfigError

PROFILE_FILE_NAME = "fastdds_profile.xml"
PROFILE_ENV_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
OVERRIDE_ENV_VAR = "CAUSTIC_ROS_FASTDDS_PROFILE"


def shipped_profile_path() -> Path | None:
    """The installed ``share/caustic_ros/config`` copy, else the source tree's ``config/``."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            installed = Path(get_package_share_directory("caustic_ros")) / "config" / PROFILE_FILE_NAME
        except (PackageNotFoundError, OSError):  # OSError: no AMENT_PREFIX_PATH (a plain venv)
            installed = None
        if installed is not None and installed.is_file():
            return installed
    except ImportError:
        pass
    source_tree = Path(__file__).resolve().parents[2] / "config" / PROFILE_FILE_NAME
    return source_tree if source_tree.is_file() else None


def apply_fastdds_profile(environ: dict[str, str] | None = None) -> Path | None:
    """Set the Fast DDS profile variables in ``environ`` (default ``os.environ``).

    Returns:
        The profile now in effect for Fast DDS, or ``None`` when another RMW is selected,
        the user disabled it, or no profile file is found.

    Raises:
        ConfigError: ``CAUSTIC_ROS_FASTDDS_PROFILE`` names a file that does not exist.
    """
    env = os.environ if environ is None else environ
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps"):
        return None
    for name in PROFILE_ENV_VARS:
        if env.get(name):
            return Path(env[name])
    override = env.get(OVERRIDE_ENV_VAR)
    if override is not None and override.strip().lower() in ("", "none", "off"):
        return None
    if override:
        profile = Path(override)
        if not profile.is_file():
            msg = f"{OVERRIDE_ENV_VAR}={override} does not name a file"
            raise ConfigError(msg)
    else:
        profile = shipped_profile_path()
        if profile is None:
            return None
    for name in PROFILE_ENV_VARS:
        env[name] = str(profile)
    return profile
