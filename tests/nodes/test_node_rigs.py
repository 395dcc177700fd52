"""Which rigs a stereo node runs: ``cameras`` where given, else ``left_camera`` + ``right_camera``."""

from __future__ import annotations

import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.nodes.stereo_node import node_rigs
from caustic_ros.pipeline.stereo_parameters import default_stereo_values, stereo_settings
from caustic_ros.pipeline.stereo_runner import CameraPair


def rigs(use_cameras: bool = True, namespace: str = "", **values: object) -> list[CameraPair]:
    settings = stereo_settings(default_stereo_values() | values)

    def resolve(name: str) -> str:
        return name if name.startswith("/") else f"{namespace}/{name}"

    return node_rigs(settings, resolve, use_cameras=use_cameras)[0]


def test_without_cameras_the_rig_is_left_camera_and_right_camera() -> None:
    assert rigs(use_cameras=False, left_camera="/x/left", right_camera="/x/right") == [
        CameraPair("/x/left", "/x/right", "/x")]


def test_a_single_camera_is_a_rig_of_its_own_under_its_resolved_namespace() -> None:
    assert rigs(namespace="/ns", cameras=["front"]) == [CameraPair.mono("/ns/front")]


def test_left_camera_and_right_camera_pair_cameras_of_any_names_and_the_rest_go_alone_or_in_pairs() -> None:
    found = rigs(cameras=["/cam0", "/cam1", "/down", "/aft/left", "/aft/right"], left_camera="/cam0",
                 right_camera="/cam1", rig_namespace="/rig")
    assert found == [CameraPair("/cam0", "/cam1", "/rig"), CameraPair("/aft/left", "/aft/right", "/aft"),
                     CameraPair.mono("/down")]


def test_two_rigs_of_one_namespace_are_refused() -> None:
    with pytest.raises(ConfigError, match="one namespace"):
        rigs(cameras=["/a/left", "/a/right", "/b/left", "/b/right"], left_camera="/a/left", right_camera="/a/right",
             rig_namespace="/b")
