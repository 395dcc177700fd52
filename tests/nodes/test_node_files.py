"""Parameter files, launch file, message examples and the node's plain-code helpers."""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path
from typing import Any

import pytest
import yaml

from caustic_ros.errors import ConfigError
from caustic_ros.nodes.dds_profile import OVERRIDE_ENV_VAR, apply_fastdds_profile, shipped_profile_path
from caustic_ros.nodes.frame_stats import LEVEL_OK, LEVEL_STALE, LEVEL_WARN, FrameStats
from caustic_ros.pipeline.mask_parameters import MASK_NODE_PARAMETERS, default_values, validate_mask_node_values
from caustic_ros.nodes.message_yaml import message_to_yaml

REPO = Path(__file__).resolve().parents[2]
PARAMETER_FILES = sorted((REPO / "config").glob("*_mask.yaml"))


def test_both_parameter_files_exist() -> None:
    assert {p.name for p in PARAMETER_FILES} >= {"stereo_mask.yaml", "mono_mask.yaml"}


@pytest.mark.parametrize("path", PARAMETER_FILES, ids=lambda p: p.name)
def test_parameter_files_set_every_node_parameter_to_a_valid_value(path: Path) -> None:
    document = yaml.safe_load(path.read_text())
    assert list(document) == ["/**"]  # applies under any namespace and node name
    values = document["/**"]["ros__parameters"]
    from caustic_ros.pipeline.stereo_parameters import (
        SINGLE_CAMERA_PARAMETERS,
        STEREO_NODE_PARAMETERS,
        stereo_settings,
    )

    # A single camera's file sets what its features take; a rig's, everything.
    stereo_table = (STEREO_NODE_PARAMETERS if path.name.startswith("stereo")
                    else tuple(spec for spec in STEREO_NODE_PARAMETERS if spec.name in SINGLE_CAMERA_PARAMETERS))
    tables = MASK_NODE_PARAMETERS + stereo_table
    assert set(values) == {spec.name for spec in tables}
    for spec in tables:
        assert type(values[spec.name]) is type(spec.default), spec.name  # ROS refuses type changes
    settings = validate_mask_node_values({spec.name: values[spec.name] for spec in MASK_NODE_PARAMETERS})
    assert settings.cameras
    if path.name.startswith("stereo"):
        stereo = stereo_settings({spec.name: values[spec.name] for spec in STEREO_NODE_PARAMETERS})
        assert (stereo.left_camera, stereo.right_camera) == settings.cameras


def test_defaults_are_valid_and_the_contracted_cameras() -> None:
    settings = validate_mask_node_values(default_values())
    assert settings.cameras == ("/stereo/left", "/stereo/right")
    assert (settings.qos_reliability, settings.mask.invert_mask) == ("auto", False)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"segmenter": "magic"}, "segmenter must be one of onnx, threshold, got 'magic'"),
        ({"threshold": 1.0}, r"threshold must be a number in \[0.01, 0.99\], got 1.0"),
        ({"threshold": "banana"}, r"threshold must be a number in \[0.01, 0.99\], got 'banana'"),
        ({"margin_px": -1}, r"margin_px must be an integer in \[0, 64\], got -1"),
        ({"margin_px": 2.0}, "margin_px must be an integer"),
        ({"inference_long_side": 16}, r"inference_long_side must be 0 or an integer in \[32, 8192\]"),
        ({"mask_polarity": "black"}, "mask_polarity"),
        ({"cameras": []}, "camera namespaces"),
        ({"cameras": ["stereo//left"]}, "camera namespaces"),
        ({"cameras": ["/stereo/left/"]}, "camera namespaces"),
        ({"cameras": ["/a", "/a"]}, "twice"),
        ({"queue_size": 0}, "queue_size"),
        ({"max_latency_s": 0.0}, "max_latency_s"),
        ({"qos_reliability": "sometimes"}, "qos_reliability"),
        ({"input_transport": "theora"}, "input_transport"),
    ],
)
def test_invalid_parameter_values_raise_config_error(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        validate_mask_node_values(default_values() | change)


def test_relative_camera_names_are_accepted_as_they_resolve_under_the_node_namespace() -> None:
    settings = validate_mask_node_values(default_values() | {"cameras": ["front", "stereo/left", "/abs/cam"]})
    assert settings.cameras == ("front", "stereo/left", "/abs/cam")


def test_the_mask_stage_and_the_node_refuse_a_value_with_the_same_words() -> None:
    from caustic_ros.pipeline.mask_processor import MaskConfig

    with pytest.raises(ConfigError) as from_stage:
        MaskConfig(threshold=0.005).validate()
    with pytest.raises(ConfigError) as from_node:
        validate_mask_node_values(default_values() | {"threshold": 0.005})
    assert str(from_stage.value) == str(from_node.value) == "threshold must be a number in [0.01, 0.99], got 0.005"


def test_frame_stats_count_and_warn_about_recent_trouble() -> None:
    stats = FrameStats(window_s=5.0)
    assert stats.snapshot(0.0).level == LEVEL_STALE
    for i in range(10):
        stats.received(i * 0.1)
        stats.processed(i * 0.1 + 0.02, 0.02 + 0.001 * i)
    snap = stats.snapshot(1.0)
    assert snap.level == LEVEL_OK
    assert snap.rate_hz == pytest.approx(10.0)
    assert snap.latency_max_ms == pytest.approx(29.0)
    assert snap.latency_median_ms == pytest.approx(24.0) and snap.latency_p95_ms == pytest.approx(29.0)
    stats.rejected(1.0, "bad step")
    stats.dropped(1.0)
    stats.dropped(1.0, late=True)
    snap = stats.snapshot(1.1)
    assert (snap.level, snap.rejected, snap.dropped, snap.dropped_late, snap.last_error) == (
        LEVEL_WARN, 1, 2, 1, "bad step")
    assert stats.snapshot(20.0).recent_rejected == 0  # out of the window, still in the totals
    assert stats.snapshot(20.0).rejected == 1


def test_frame_stats_count_drops_by_reason_and_warn_of_notices_while_they_are_recent() -> None:
    stats = FrameStats(window_s=5.0)
    stats.received(0.0)
    stats.processed(0.1, 0.1)
    stats.dropped(0.2, reason="unpaired")
    stats.dropped(0.3, reason="unpaired")
    stats.dropped(0.4, late=True)
    snap = stats.snapshot(0.5)
    assert snap.dropped_by_reason == {"unpaired": 2, "late": 1} and snap.dropped == 3 and snap.dropped_late == 1
    assert snap.level == LEVEL_WARN and "3 dropped" in snap.summary
    stats.received(10.0)
    stats.processed(10.1, 0.1)
    assert stats.snapshot(10.2).level == LEVEL_OK  # the drops are out of the window
    stats.notice(10.2, "time jumped back by 9.8 s")
    snap = stats.snapshot(10.3)
    assert (snap.level, snap.summary) == (LEVEL_WARN, "time jumped back by 9.8 s")
    assert stats.snapshot(16.0).recent_notice == ""


def test_the_shipped_fastdds_profile_is_applied_unless_the_user_chose_one(tmp_path: Path) -> None:
    shipped = shipped_profile_path()
    assert shipped is not None and shipped.name == "fastdds_profile.xml"
    env: dict[str, str] = {}
    assert apply_fastdds_profile(env) == shipped
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(shipped)
    mine = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my.xml"}
    assert str(apply_fastdds_profile(mine)) == "/etc/my.xml" and "FASTDDS_DEFAULT_PROFILES_FILE" not in mine
    assert apply_fastdds_profile({OVERRIDE_ENV_VAR: "none"}) is None
    assert apply_fastdds_profile({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}) is None
    with pytest.raises(ConfigError, match="does not name a file"):
        apply_fastdds_profile({OVERRIDE_ENV_VAR: str(tmp_path / "absent.xml")})


def test_the_shipped_fastdds_profile_is_well_formed_xml() -> None:
    import xml.etree.ElementTree as ET

    root = ET.parse(REPO / "config" / "fastdds_profile.xml").getroot()
    namespace = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
    kinds = [t.text for t in root.iter(f"{namespace}type")]
    assert kinds == ["SHM", "UDPv4"]


def test_the_launch_file_imports_only_launch_packages() -> None:
    source = (REPO / "launch" / "caustic_ros.launch.py").read_text()
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for module in modules:
                top = module.split(".")[0]
                assert top in ("launch", "launch_ros") or importlib.util.find_spec(top) is not None, module
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    # Which executables it starts is checked by running it (tests/test_package.py).


MESSAGE_EXAMPLES = {
    "caustic_mask.yaml": ("sensor_msgs.msg", "Image"),
    "caustic_probability.yaml": ("sensor_msgs.msg", "Image"),
    "caustic_mask_compressed.yaml": ("sensor_msgs.msg", "CompressedImage"),
    "diagnostics.yaml": ("diagnostic_msgs.msg", "DiagnosticArray"),
}


def assert_matches_fields(value: Any, message_class: type, where: str) -> None:
    """``value`` has exactly the fields of ``message_class``, recursively."""
    instance = message_class()
    fields = instance.get_fields_and_field_types()
    assert list(value) == list(fields), where
    for name in fields:
        child = getattr(instance, name)
        if hasattr(child, "get_fields_and_field_types"):
            assert_matches_fields(value[name], type(child), f"{where}.{name}")


@pytest.mark.parametrize("name", MESSAGE_EXAMPLES)
def test_message_examples_parse_and_match_their_message_type(name: str) -> None:
    module, class_name = MESSAGE_EXAMPLES[name]
    message_class = getattr(importlib.import_module(module), class_name)
    text = (REPO / "msg_examples" / name).read_text()
    assert text.rstrip().endswith("---")
    document = yaml.safe_load(text.split("\n---")[0])
    assert_matches_fields(document, message_class, name)
    if class_name == "Image":
        assert document["encoding"] == "mono8" and document["step"] == document["width"]
        assert document["data"][-1] == "..." and set(document["data"][:-1]) <= set(range(256))
    elif class_name == "CompressedImage":
        assert document["format"] == "mono8; png compressed "
        assert document["data"][:8] == [137, 80, 78, 71, 13, 10, 26, 10]  # the PNG signature
    else:
        from diagnostic_msgs.msg import DiagnosticStatus

        status = document["status"][0]
        assert_matches_fields(status, DiagnosticStatus, "status[0]")
        keys = {kv["key"] for kv in status["values"]}
        assert {"rate_hz", "latency_mean_ms", "latency_p95_ms", "latency_max_ms", "frames_received",
                "frames_processed", "frames_dropped", "frames_dropped_late", "frames_rejected", "frames_waiting",
                "image_topic", "qos", "publishers", "incompatible_publishers", "temporal_reference_frames",
                "temporal_resets", "last_error"} <= keys


def test_echo_yaml_truncates_long_arrays_and_keeps_short_ones() -> None:
    from sensor_msgs.msg import Image

    msg = Image(height=1, width=3, encoding="mono8", step=3)
    msg.data = bytes([1, 2, 3])
    full = yaml.safe_load(message_to_yaml(msg).split("---")[0])
    assert full["data"] == [1, 2, 3]
    short = yaml.safe_load(message_to_yaml(msg, truncate_length=2).split("---")[0])
    assert short["data"] == [1, 2, "..."]
