"""ROS 2 parameter files of caustic_mask_node read into the mask stage's configuration."""

from __future__ import annotations

import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.pipeline.mask_processor import MaskConfig
from caustic_ros.pipeline.params import load_mask_params, mask_params_from_dict


def write(tmp_path, text):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


def test_the_node_section_sets_every_mask_parameter_and_the_cameras(tmp_path):
    path = write(tmp_path, """
caustic_mask_node:
  ros__parameters:
    segmenter: threshold
    model_path: /models/caustic.onnx
    threshold: 0.4
    margin_px: 3
    publish_probability: true
    mask_polarity: clean_white
    cameras: [stereo/left, /stereo/right/]
""")
    params = load_mask_params(path)
    assert params.mask == MaskConfig(segmenter="threshold", model_path="/models/caustic.onnx", threshold=0.4,
                                     margin_px=3, publish_probability=True, invert_mask=True)
    assert params.cameras == ("/stereo/left", "/stereo/right")


def test_the_node_section_overrides_the_wildcard_section(tmp_path):
    path = write(tmp_path, """
/**:
  ros__parameters:
    threshold: 0.3
    margin_px: 5
/rov/caustic_mask_node:
  ros__parameters:
    threshold: 0.6
""")
    params = load_mask_params(path)
    assert (params.mask.threshold, params.mask.margin_px) == (0.6, 5)


def test_grouped_mask_parameters_are_read_as_dotted_names(tmp_path):
    path = write(tmp_path, "caustic_mask_node:\n  ros__parameters:\n    mask: {threshold: 0.7, sliding_window: true}\n")
    params = load_mask_params(path)
    assert params.mask.threshold == 0.7 and params.mask.sliding_window is True


def test_unknown_parameters_are_listed_as_ignored_and_other_nodes_skipped(tmp_path):
    path = write(tmp_path, """
caustic_mask_node:
  ros__parameters: {threshold: 0.5, qos_depth: 10, input_transport: compressed, treshold: 0.2}
caustic_feature_node:
  ros__parameters: {threshold: 0.9}
""")
    params = load_mask_params(path)
    assert params.ignored == ("treshold",)  # the live node's DDS settings are known, the typo is not
    assert params.mask.threshold == 0.5 and params.input_transport == "compressed"


@pytest.mark.parametrize("text, message", [
    ("caustic_mask_node:\n  ros__parameters:\n    threshold: 1.5\n", r"threshold must be (?:a number )?in \["),
    ("caustic_mask_node:\n  ros__parameters:\n    mask_polarity: black\n", "mask_polarity"),
    ("caustic_mask_node:\n  ros__parameters:\n    margin_px: 2.5\n", "margin_px must be an integer"),
    ("caustic_mask_node:\n  ros__parameters:\n    cameras: /stereo/left\n", "cameras must be a list"),
    ("caustic_mask_node:\n  ros__parameters:\n    input_transport: theora\n", "input_transport must be"),
    ("caustic_mask_node:\n  ros__parameters:\n    inference_long_side: 20\n", "inference_long_side must be 0"),
    ("caustic_mask_node:\n  ros__parameters:\n    temporal_frames: 40\n",
     r"temporal_frames must be (?:an integer )?in \["),
    ("caustic_mask_node:\n  ros__parameters:\n    temporal_interval_s: -1.0\n",
     r"temporal_interval_s must be (?:a number )?in \["),
    ("caustic_mask_node:\n  threshold: 0.5\n", "has no ros__parameters"),
    ("other_node:\n  ros__parameters: {}\n", "no section for caustic_mask_node"),
    ("caustic_mask_node: [unclosed\n", "not valid YAML"),
    ("- just a list\n", "expected a mapping"),
])
def test_a_bad_file_is_one_config_error_line_naming_the_file(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message) as caught:
        load_mask_params(write(tmp_path, text))
    assert "\n" not in str(caught.value) and "params.yaml" in str(caught.value)


def test_a_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read parameter file"):
        load_mask_params(tmp_path / "missing.yaml")


def test_flat_parameters_as_a_node_holds_them_build_the_same_config():
    params = mask_params_from_dict({"mask.threshold": 0.45, "segmenter": "threshold", "mask_polarity": "caustic_white"})
    assert params.mask == MaskConfig(segmenter="threshold", threshold=0.45, invert_mask=False)


def test_the_working_size_defaults_to_the_measured_best_and_can_be_turned_off(tmp_path):
    assert load_mask_params(write(tmp_path, "caustic_mask_node:\n  ros__parameters: {}\n")).mask.inference_long_side == 640
    native = load_mask_params(write(tmp_path, "caustic_mask_node:\n  ros__parameters:\n    inference_long_side: 0\n"))
    assert native.mask.inference_long_side == 0


def test_the_temporal_reference_is_set_by_the_file(tmp_path):
    default = load_mask_params(write(tmp_path, "caustic_mask_node:\n  ros__parameters: {}\n")).mask
    assert (default.temporal_frames, default.temporal_interval_s) == (4, 0.25)
    off = load_mask_params(write(tmp_path, "caustic_mask_node:\n  ros__parameters:\n    temporal_frames: 0\n"
                                           "    temporal_interval_s: 0.5\n")).mask
    assert (off.temporal_frames, off.temporal_interval_s) == (0, 0.5)


def test_strict_reading_refuses_an_unknown_parameter_and_suggests_the_known_one(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    treshold: 0.3\n    mask: {margn_px: 2}\n")
    assert load_mask_params(path).ignored == ("mask.margn_px", "treshold")  # lenient: listed, as a node would warn
    with pytest.raises(ConfigError) as caught:
        load_mask_params(path, strict=True)
    assert str(caught.value) == (f"parameter file {path}: unknown parameters mask.margn_px (did you mean "
                                 f"mask.margin_px?), treshold (did you mean threshold?)")


def test_an_unknown_name_without_a_close_match_lists_the_known_names(tmp_path):
    path = write(tmp_path, "caustic_mask_node:\n  ros__parameters:\n    frobnicate: true\n")
    with pytest.raises(ConfigError, match=r"unknown parameter frobnicate; known parameters: .*cameras, .*threshold"):
        load_mask_params(path, strict=True)
    assert load_mask_params(path).unknown_message().startswith("unknown parameter frobnicate; known parameters:")


def test_ros_own_node_parameters_are_never_unknown(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    use_sim_time: true\n"
                           "    start_type_description_service: false\n"
                           "    qos_overrides:\n      /stereo/left/image_raw:\n"
                           "        subscription:\n          reliability: reliable\n")
    params = load_mask_params(path, strict=True)
    assert params.ignored == () and params.unknown_message() == ""


def test_strict_reading_checks_names_before_values(tmp_path):
    path = write(tmp_path, "caustic_mask_node:\n  ros__parameters:\n    threshold: 2.0\n    treshold: 0.3\n")
    with pytest.raises(ConfigError, match="did you mean threshold"):
        load_mask_params(path, strict=True)
    with pytest.raises(ConfigError, match="threshold must be"):
        load_mask_params(path)
