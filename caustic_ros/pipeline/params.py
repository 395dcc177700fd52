"""ROS 2 parameter files -> :class:`MaskConfig`, shared by ``caustic_mask_node`` and replay.

The file is the one ``ros2 run ... --ros-args --params-file FILE`` takes::

    caustic_mask_node:          # or /caustic_mask_node, /ns/caustic_mask_node, /**
      ros__parameters:
        segmenter: onnx
        model_path: ""
        threshold: 0.5
        margin_px: 2
        publish_probability: false
        mask_polarity: caustic_white   # or clean_white (255 = clean)
        cameras: [/stereo/left, /stereo/right]
        input_transport: raw           # or compressed

Nested maps are read as dotted names (``mask: {threshold: 0.4}`` is ``mask.threshold``)
and a leading ``mask.`` is accepted, so both flat and grouped layouts work. Sections
of the wildcard ``/**`` apply first, the node's own section overrides them.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from caustic_ros.errors import ConfigError
from caustic_ros.pipeline.mask_parameters import PARAMETERS_BY_NAME, default_values, validate_mask_node_values
from caustic_ros.pipeline.mask_processor import MaskConfig

#: The node whose section the mask parameters are read from.
MASK_NODE_NAME = "caustic_mask_node"

@dataclasses.dataclass(frozen=True)
class MaskParams:
    """What a parameter file says about the mask stage.

    Attributes:
        mask: the mask stage's configuration.
        cameras: camera namespaces listed in the file, empty if none were given.
        input_transport: ``raw`` or ``compressed`` if the file says which image topic
            to read, else ``None``.
        ignored: parameter names in the node's section that neither the mask stage nor
            the live node knows (typos, other tools' settings; callers may warn).
    """

    mask: MaskConfig
    cameras: tuple[str, ...] = ()
    input_transport: str | None = None
    ignored: tuple[str, ...] = ()


def load_mask_params(path: str | os.PathLike[str], node_name: str = MASK_NODE_NAME) -> MaskParams:
    """Read a ROS 2 parameter YAML file.

    Raises:
        ConfigError: one line, for a missing or unparsable file, a file without a
            section for ``node_name`` or ``/**``, or an invalid value.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        msg = f"cannot read parameter file {path}: {exc.strerror}"
        raise ConfigError(msg) from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = " ".join(str(exc).split())[:200]
        msg = f"parameter file {path} is not valid YAML: {first}"
        raise ConfigError(msg) from None
    try:
        return mask_params_from_document(document, node_name)
    except ConfigError as exc:
        msg = f"parameter file {path}: {exc}"
        raise ConfigError(msg) from None


def mask_params_from_document(document: Any, node_name: str = MASK_NODE_NAME) -> MaskParams:
    """Pick the sections for ``node_name`` out of a loaded parameter YAML document."""
    if not isinstance(document, Mapping):
        msg = "expected a mapping of node names to {ros__parameters: ...}"
        raise ConfigError(msg)
    merged: dict[str, Any] = {}
    found = False
    # Wildcards first so that the node's own section wins.
    for key in sorted(document, key=lambda name: 0 if str(name) in ("/**", "**") else 1):
        name = str(key)
        if name not in ("/**", "**") and name.rstrip("/").split("/")[-1] != node_name:
            continue
        section = document[key]
        if not isinstance(section, Mapping) or "ros__parameters" not in section:
            msg = f"section {name!r} has no ros__parameters"
            raise ConfigError(msg)
        parameters = section["ros__parameters"]
        if parameters is None:
            parameters = {}
        if not isinstance(parameters, Mapping):
            msg = f"ros__parameters of {name!r} must be a mapping"
            raise ConfigError(msg)
        merged.update(_flatten(parameters))
        found = True
    if not found:
        msg = f"no section for {node_name} or /** (found: {', '.join(map(str, document)) or 'nothing'})"
        raise ConfigError(msg)
    return mask_params_from_dict(merged)


def mask_params_from_dict(parameters: Mapping[str, Any]) -> MaskParams:
    """Build :class:`MaskParams` from flat parameter names and values (as the node has them).

    Values are type-checked against the node's parameter table and validated by the
    same function the live node uses, so a file accepted here is accepted there.

    Raises:
        ConfigError: a value of the wrong type or out of range.
    """
    given: dict[str, Any] = {}
    ignored: list[str] = []
    for raw_name, value in parameters.items():
        name = raw_name.removeprefix("mask.")
        spec = PARAMETERS_BY_NAME.get(name)
        if spec is None:
            ignored.append(raw_name)
            continue
        kind = type(spec.default)
        if kind is float:
            value = _as_float(name, value)
        elif kind is int:
            value = _as_int(name, value)
        elif kind is bool:
            value = _as_bool(name, value)
        elif kind is str:
            value = _as_str(name, value)
        else:
            value = _as_cameras(value)
        given[name] = value
    settings = validate_mask_node_values(default_values() | given)
    return MaskParams(mask=settings.mask, cameras=settings.cameras if "cameras" in given else (),
                      input_transport=settings.input_transport if "input_transport" in given else None,
                      ignored=tuple(sorted(ignored)))


def _flatten(parameters: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in parameters.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        msg = f"{name} must be a number, got {value!r}"
        raise ConfigError(msg)
    return float(value)


def _as_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        msg = f"{name} must be an integer, got {value!r}"
        raise ConfigError(msg)
    return value


def _as_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        msg = f"{name} must be true or false, got {value!r}"
        raise ConfigError(msg)
    return value


def _as_str(name: str, value: Any) -> str:
    if not isinstance(value, str):
        msg = f"{name} must be a string, got {value!r}"
        raise ConfigError(msg)
    return value


def _as_cameras(value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(item, str) and item for item in value):
        msg = f"cameras must be a list of camera namespaces, got {value!r}"
        raise ConfigError(msg)
    return tuple(normalize_camera(item) for item in value)


def normalize_camera(namespace: str) -> str:
    """``stereo/left/`` -> ``/stereo/left``: the form topics are joined to."""
    return "/" + namespace.strip("/")
