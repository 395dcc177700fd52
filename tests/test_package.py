"""The ROS package files: package.xml's rosdep keys, the LICENSE it names, the launch file.

The launch file runs here with small stand-ins for ``launch`` and ``launch_ros`` (not
installable from PyPI) that record what it declares; ``ament_index_python`` is the real one.
"""

from __future__ import annotations

import ast
import importlib.util
import re
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE_XML = ET.parse(REPO / "package.xml").getroot()
LAUNCH_FILE = REPO / "launch" / "caustic_ros.launch.py"

#: Every module the package and its launch file import at run time -> its rosdep key.
#: ``None``: no rosdep key exists; package.xml then names its pip command in a comment.
RUN_TIME_KEYS: dict[str, str | None] = {
    "rclpy": "rclpy",
    "rcl_interfaces": "rcl_interfaces",
    "sensor_msgs": "sensor_msgs",
    "builtin_interfaces": "builtin_interfaces",
    "std_msgs": "std_msgs",
    "geometry_msgs": "geometry_msgs",
    "nav_msgs": "nav_msgs",
    "stereo_msgs": "stereo_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "tf2_ros": "tf2_ros",
    "ament_index_python": "ament_index_python",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "numpy": "python3-numpy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "psutil": "python3-psutil",
    "onnxruntime": "python3-onnxruntime-pip",
    "rosbags": "python3-rosbags-pip",
    "mcap": None,
}
#: The training extra (setup.py extras_require["train"]): caustic-ros train and bench's
#: comparisons only, installed with pip, never by rosdep.
TRAIN_EXTRA = {"torch", "torchvision", "onnx"}
#: The evaluation extra (setup.py extras_require["eval"], requirements/eval.txt): eval and
#: bench only, installed with pip.
EVAL_EXTRA = {"matplotlib", "pycolmap"}


def _third_party_imports() -> dict[str, set[str]]:
    """Top-level module -> the files importing it, over caustic_ros/ and launch/."""
    found: dict[str, set[str]] = {}
    for path in [*sorted((REPO / "caustic_ros").rglob("*.py")), LAUNCH_FILE]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules = [node.module]
            else:
                continue
            for module in modules:
                top = module.split(".")[0]
                if top not in sys.stdlib_module_names and top != "caustic_ros":
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def test_every_run_time_import_has_its_rosdep_key_and_nothing_else_is_declared() -> None:
    imports = _third_party_imports()
    unknown = {m: sorted(files) for m, files in imports.items() if m not in RUN_TIME_KEYS and m not in TRAIN_EXTRA | EVAL_EXTRA}
    assert not unknown, f"new imports: give them a rosdep key in package.xml and in RUN_TIME_KEYS: {unknown}"
    wanted = {RUN_TIME_KEYS[m] for m in imports if RUN_TIME_KEYS.get(m)}
    declared = {e.text for e in PACKAGE_XML if e.tag in ("exec_depend", "depend")}
    assert declared == wanted, (f"missing: {sorted(wanted - declared)}; "
                                f"declared but not imported: {sorted(declared - wanted)}")
    text = (REPO / "package.xml").read_text()
    for module in (m for m in imports if m in RUN_TIME_KEYS and RUN_TIME_KEYS[m] is None):
        assert re.search(rf"pip install [^>]*\b{module}\b", text), f"package.xml: say how to install {module}"


def test_package_xml_follows_the_format_3_order_and_names_a_real_license() -> None:
    assert PACKAGE_XML.get("format") == "3"
    tags = " ".join(e.tag for e in PACKAGE_XML)
    depends = "build_depend|build_export_depend|buildtool_depend|buildtool_export_depend|exec_depend|depend" \
              "|doc_depend|test_depend|conflict|replace"
    order = rf"name version description( maintainer)+( license)+( url)*( author)*( ({depends}))*( export)?"
    assert re.fullmatch(order, tags), tags
    assert PACKAGE_XML.findtext("export/build_type") == "ament_python"
    license_element = PACKAGE_XML.find("license")
    assert license_element is not None and license_element.text == "Apache-2.0"
    licence = (REPO / license_element.get("file", "LICENSE")).read_text()
    assert "Apache License" in licence and "Version 2.0, January 2004" in licence
    assert "END OF TERMS AND CONDITIONS" in licence
    assert re.search(r'\(f"share/\{PACKAGE\}", \[[^\]]*"LICENSE"', (REPO / "setup.py").read_text())


class _Recorded:
    """What a launch class was called with; equal when called alike."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and (self.args, self.kwargs) == (other.args, other.kwargs)  # type: ignore[attr-defined]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(*{self.args!r}, **{self.kwargs!r})"


def _recording_module(name: str) -> types.ModuleType:
    """A module whose every attribute is a :class:`_Recorded` subclass of that name."""
    module = types.ModuleType(name)

    def __getattr__(attribute: str) -> type:
        if attribute.startswith("__"):
            raise AttributeError(attribute)
        cls = type(attribute, (_Recorded,), {"__module__": name})
        setattr(module, attribute, cls)
        return cls

    module.__getattr__ = __getattr__  # type: ignore[method-assign]
    return module


FAKE_MODULES = ("launch", "launch.actions", "launch.substitutions", "launch.conditions",
                "launch_ros", "launch_ros.actions", "launch_ros.parameter_descriptions", "launch_ros.substitutions")


@pytest.fixture
def launch_modules(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> dict[str, types.ModuleType]:
    """Recording ``launch``/``launch_ros`` modules, and caustic_ros installed in an ament prefix."""
    modules = {name: _recording_module(name) for name in FAKE_MODULES}
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
        parent, _, child = name.rpartition(".")
        if parent:
            setattr(modules[parent], child, module)
    share = tmp_path / "install" / "share"
    (share / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (share / "ament_index" / "resource_index" / "packages" / "caustic_ros").write_text("")
    (share / "caustic_ros").symlink_to(REPO, target_is_directory=True)  # config/ as installed
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    return modules


def _generate(monkeypatch: pytest.MonkeyPatch, environment: dict[str, str]) -> list[Any]:
    for name in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "CAUSTIC_ROS_FASTDDS_PROFILE"):
        monkeypatch.delenv(name, raising=False)
    for name, value in environment.items():
        monkeypatch.setenv(name, value)
    spec = importlib.util.spec_from_file_location("caustic_ros_launch", LAUNCH_FILE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert type(description).__name__ == "LaunchDescription"
    return list(description.args[0])


def test_the_launch_file_declares_namespace_params_use_sim_time_and_correct_and_passes_them_to_the_nodes(
        monkeypatch: pytest.MonkeyPatch, launch_modules: dict[str, types.ModuleType]) -> None:
    actions = _generate(monkeypatch, {})
    arguments = {a.args[0]: a.kwargs for a in actions if type(a).__name__ == "DeclareLaunchArgument"}
    assert set(arguments) == {"namespace", "params", "use_sim_time", "correct"}
    assert arguments["namespace"]["default_value"] == "" and arguments["correct"]["default_value"] == "false"
    assert arguments["use_sim_time"]["default_value"] == "false"
    params = Path(arguments["params"]["default_value"])
    assert params.parts[-3:] == ("caustic_ros", "config", "stereo_mask.yaml") and params.is_file()
    nodes = [a for a in actions if type(a).__name__ == "Node"]
    assert [n.kwargs["executable"] for n in nodes] == ["caustic_mask_node", "caustic_feature_node",
                                                        "caustic_odometry_node", "caustic_corrector_node"]
    condition = launch_modules["launch.conditions"].IfCondition
    assert [n.kwargs["condition"] for n in nodes] == [None, None, None,
                                                      condition(launch_modules["launch.substitutions"]
                                                                .LaunchConfiguration("correct"))]
    setup_py = (REPO / "setup.py").read_text()
    configuration = launch_modules["launch.substitutions"].LaunchConfiguration
    value = launch_modules["launch_ros.parameter_descriptions"].ParameterValue
    for node in (n.kwargs for n in nodes):
        assert node["package"] == "caustic_ros" and f'"{node["executable"]} = caustic_ros.' in setup_py
        assert node["namespace"] == configuration("namespace")
        # The file as a whole (its own keys, /** in the shipped ones, pick the node), then the argument.
        assert node["parameters"] == [configuration("params"),
                                      {"use_sim_time": value(configuration("use_sim_time"), value_type=bool)}]


@pytest.mark.parametrize("environment", [
    {},
    {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
    {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"},
], ids=["unset", "fastrtps_set", "fastdds_set"])
def test_the_launch_file_leaves_the_fast_dds_profile_variables_to_the_user_and_the_node(
        monkeypatch: pytest.MonkeyPatch, launch_modules: dict[str, types.ModuleType],
        environment: dict[str, str]) -> None:
    actions = _generate(monkeypatch, environment)
    for action in actions:
        assert "ENVIRONMENT" not in type(action).__name__.upper(), action
    assert not any("PROFILES_FILE" in repr(action) for action in actions)
