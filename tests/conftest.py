"""Shared fixtures: small real bags written in ``tmp_path`` with rosbags' own writers."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

JAZZY = get_typestore(Stores.ROS2_JAZZY)
NOETIC = get_typestore(Stores.ROS1_NOETIC)

#: Every bag layout the replay accepts.
BAG_KINDS = ("rosbag2_mcap", "rosbag2_sqlite3", "bare_mcap", "bare_db3", "rosbag1")

WIDTH, HEIGHT = 64, 48
FRAMES_PER_CAMERA = 4
#: Log times trail header stamps, as a recorder receiving the frames would record them.
LOG_DELAY_NS = 3_000_000


REPO_ROOT = Path(__file__).resolve().parents[1]


def run_caustic_ros(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run ``caustic-ros`` in a separate process as a user would (the venv's console script)."""
    script = Path(sys.executable).with_name("caustic-ros")
    command = [str(script)] if script.exists() else [
        sys.executable, "-c", "import sys; from caustic_ros.cli import main; sys.exit(main())"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")])))
    return subprocess.run([*command, *args], capture_output=True, text=True, timeout=timeout, env=env, check=False)


@pytest.fixture
def cli() -> Callable[..., subprocess.CompletedProcess[str]]:
    """:func:`run_caustic_ros`: ``cli("replay", INPUT, "--output", OUT)``."""
    return run_caustic_ros


def write_brightness_model(path: Path, *, output: str = "probability", gain: float = 30.0,
                           metadata: dict[str, str] | None = None,
                           channel_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> Path:
    """A real ONNX segmenter following the model contract: ``sigmoid(gain * (mean colour - 0.5))``.

    Bright pixels come out caustic, dark ones clean; ``output`` picks the contract's
    output kind (``probability``, ``logit``, ``logits2``, or ``log_gain``: then the model
    says ``log G = gain * (mean colour - 0.5)``). ``channel_weights`` weigh
    the input channels in the model's own colour order (they sum to 3 for a plain mean).
    """
    import onnx
    from onnx import TensorProto, helper

    from caustic_ros.core.model_contract import ModelContract

    weight = helper.make_tensor("w", TensorProto.FLOAT, [1, 3, 1, 1], [gain * w / 3.0 for w in channel_weights])
    bias = helper.make_tensor("b", TensorProto.FLOAT, [1], [-gain / 2.0])
    nodes = [helper.make_node("Conv", ["image", "w", "b"], ["logit"])]
    if output == "probability":
        nodes.append(helper.make_node("Sigmoid", ["logit"], ["probability"]))
    elif output == "logits2":
        nodes.append(helper.make_node("Neg", ["logit"], ["negative"]))
        nodes.append(helper.make_node("Concat", ["negative", "logit"], ["logits2"], axis=1))
    elif output == "log_gain":
        nodes.append(helper.make_node("Identity", ["logit"], ["log_gain"]))
    graph = helper.make_graph(
        nodes, "brightness",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", 3, "h", "w"])],
        [helper.make_tensor_value_info(nodes[-1].output[0], TensorProto.FLOAT, ["n", None, "h", "w"])],
        initializer=[weight, bias],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    entries = ModelContract(output=output, architecture="brightness").to_metadata()
    entries.update(metadata or {})
    for key, value in entries.items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def write_excess_light_model(path: Path, *, gain: float = 40.0, level: float = 0.08) -> Path:
    """A real ONNX video model following the contract (``reference = luma_darkest``):
    ``sigmoid(gain * (mean colour - reference - level))``, i.e. caustic where the frame is
    brighter than its temporal reference by more than ``level``."""
    import onnx
    from onnx import TensorProto, helper

    from caustic_ros.core.model_contract import REFERENCE_KIND, ModelContract

    weight = helper.make_tensor("w", TensorProto.FLOAT, [1, 4, 1, 1], [gain / 3.0] * 3 + [-gain])
    bias = helper.make_tensor("b", TensorProto.FLOAT, [1], [-gain * level])
    nodes = [helper.make_node("Concat", ["image", "reference"], ["both"], axis=1),
             helper.make_node("Conv", ["both", "w", "b"], ["logit"]),
             helper.make_node("Sigmoid", ["logit"], ["probability"])]
    graph = helper.make_graph(
        nodes, "excess_light",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", 3, "h", "w"]),
         helper.make_tensor_value_info("reference", TensorProto.FLOAT, ["n", 1, "h", "w"])],
        [helper.make_tensor_value_info("probability", TensorProto.FLOAT, ["n", 1, "h", "w"])],
        initializer=[weight, bias],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    entries = ModelContract(architecture="excess_light", reference=REFERENCE_KIND).to_metadata()
    entries["caustic_ros.train.families"] = "sand_ripples,pebbles,cobbles,flat_rock,mixed_bright"
    for key, value in entries.items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="session")
def video_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """:func:`write_excess_light_model` in a session-wide temporary folder."""
    return write_excess_light_model(tmp_path_factory.mktemp("video_model") / "excess_light.onnx")


@pytest.fixture
def brightness_model(tmp_path: Path) -> Callable[..., Path]:
    """Factory of :func:`write_brightness_model` files in ``tmp_path``: ``brightness_model("m.onnx", output=...)``."""

    def make(name: str = "tiny.onnx", **options: Any) -> Path:
        return write_brightness_model(tmp_path / name, **options)

    return make


@dataclasses.dataclass(frozen=True)
class RecordedMessage:
    """One message as a ROS 2 reader must see it: ``data`` is its CDR (Jazzy) encoding."""

    topic: str
    msgtype: str
    log_time_ns: int
    stamp_ns: int
    data: bytes


@dataclasses.dataclass(frozen=True)
class RecordedBag:
    """A bag on disk and what was recorded in it, in recording order."""

    path: Path
    kind: str
    messages: tuple[RecordedMessage, ...]

    def frames(self, topic: str) -> list[RecordedMessage]:
        return [message for message in self.messages if message.topic == topic]


def tree_digest(path: Path) -> str:
    """sha256 over every file (name and bytes) under ``path``, or of the file itself."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        digest.update(str(file.relative_to(path) if path.is_dir() else file.name).encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()


def _make(typestore: Any, msgtype: str, **values: Any) -> Any:
    """A message of ``typestore``; field names matched case-insensitively (ROS 1 ``K`` vs ROS 2 ``k``)."""
    names = [name for name, _ in typestore.fielddefs[msgtype][1]]
    by_lower = {name.lower(): name for name in names}
    kwargs = {by_lower[key.lower()]: value for key, value in values.items() if key.lower() in by_lower}
    for name in names:
        if name not in kwargs and name == "seq":
            kwargs[name] = 0
    return typestore.types[msgtype](**kwargs)


def _header(typestore: Any, stamp_ns: int, frame_id: str) -> Any:
    time_type = "builtin_interfaces/msg/Time"
    stamp = typestore.types[time_type](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return _make(typestore, "std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def caustic_scene(index: int, channels: int, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    """``(H, W, 3)`` BGR or ``(H, W)`` mono uint8: dim seabed crossed by bright moving bands."""
    rng = np.random.default_rng(index)
    base = rng.integers(40, 80, size=(height, width, 3), dtype=np.uint8)
    column = (8 + 9 * index) % max(1, width - 6)
    base[:, column:column + 6] = 250
    row = (10 + index) % max(1, height - 4)
    base[row:row + 4, :] = 240
    return base if channels == 3 else cv2.cvtColor(base, cv2.COLOR_BGR2GRAY)


def _messages(typestore: Any, *, bad_frame: bool, frames: int, width: int,
              height: int) -> list[tuple[str, str, int, int, Any]]:
    """``(topic, msgtype, log_time_ns, stamp_ns, message)`` in recording order."""
    out: list[tuple[str, str, int, int, Any]] = []
    u8 = np.uint8
    for i in range(frames):
        stamp = 1_700_000_000 * 10**9 + i * 100_000_000
        log = stamp + LOG_DELAY_NS
        bgr = caustic_scene(i, 3, width, height)
        left = _make(typestore, "sensor_msgs/msg/Image", header=_header(typestore, stamp, "left"), height=height,
                     width=width, encoding="bgr8", is_bigendian=0, step=width * 3, data=bgr.reshape(-1))
        out.append(("/stereo/left/image_raw", "sensor_msgs/msg/Image", log, stamp, left))
        # Rows padded to step = width + 4, as some camera drivers deliver them.
        mono = caustic_scene(i + 1, 1, width, height)
        padded = np.full((height, width + 4), 7, u8)
        padded[:, :width] = mono
        right = _make(typestore, "sensor_msgs/msg/Image", header=_header(typestore, stamp, "right"), height=height,
                      width=width, encoding="mono8", is_bigendian=0, step=width + 4, data=padded.reshape(-1))
        out.append(("/stereo/right/image_raw", "sensor_msgs/msg/Image", log + 1000, stamp, right))
        ok, jpeg = cv2.imencode(".jpg", caustic_scene(i + 2, 3, width, height), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        down = _make(typestore, "sensor_msgs/msg/CompressedImage", header=_header(typestore, stamp + 5, "down"),
                     format="bgr8; jpeg compressed bgr8", data=np.frombuffer(jpeg.tobytes(), u8))
        out.append(("/down/image_raw/compressed", "sensor_msgs/msg/CompressedImage", log + 2000, stamp + 5, down))
        info = _make(typestore, "sensor_msgs/msg/CameraInfo", header=_header(typestore, stamp, "left"), height=height,
                     width=width, distortion_model="plumb_bob", d=np.zeros(5), k=np.eye(3).reshape(-1),
                     r=np.eye(3).reshape(-1), p=np.eye(3, 4).reshape(-1), binning_x=0, binning_y=0,
                     roi=_make(typestore, "sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0,
                               width=0, do_rectify=False))
        out.append(("/stereo/left/camera_info", "sensor_msgs/msg/CameraInfo", log + 3000, stamp, info))
        note = _make(typestore, "std_msgs/msg/String", data=f"depth {1.5 + i / 10:.2f} m")
        out.append(("/notes", "std_msgs/msg/String", log + 4000, log + 4000, note))
    if bad_frame:
        stamp = 1_700_000_000 * 10**9 + frames * 100_000_000
        broken = _make(typestore, "sensor_msgs/msg/Image", header=_header(typestore, stamp, "left"), height=height,
                       width=width, encoding="bgr8", is_bigendian=0, step=width * 3,
                       data=np.zeros(100, u8))  # far fewer bytes than height * step
        out.append(("/stereo/left/image_raw", "sensor_msgs/msg/Image", stamp + LOG_DELAY_NS, stamp, broken))
        garbled = _make(typestore, "sensor_msgs/msg/CompressedImage", header=_header(typestore, stamp, "down"),
                        format="jpeg", data=np.frombuffer(b"\xff\xd8\xff truncated jpeg", u8))
        out.append(("/down/image_raw/compressed", "sensor_msgs/msg/CompressedImage", stamp + LOG_DELAY_NS + 1, stamp,
                    garbled))
    return out


def write_bag(path: Path, kind: str, *, bad_frame: bool = False, frames: int = FRAMES_PER_CAMERA,
              width: int = WIDTH, height: int = HEIGHT, qos: tuple[Any, ...] = ()) -> RecordedBag:
    """Write the standard test recording at ``path`` in layout ``kind`` (see :data:`BAG_KINDS`).

    ``qos`` is recorded as the offered QoS of every rosbag2 connection.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    typestore = NOETIC if kind == "rosbag1" else JAZZY
    shape = {"bad_frame": bad_frame, "frames": frames, "width": width, "height": height}
    messages = _messages(typestore, **shape)
    expected = [RecordedMessage(topic, msgtype, log, stamp, bytes(JAZZY.serialize_cdr(msg, msgtype)))
                for (topic, msgtype, log, stamp, _), (_, _, _, _, msg) in zip(messages, _messages(JAZZY, **shape))]
    if kind == "rosbag1":
        with Writer1(path) as writer:
            conns: dict[str, Any] = {}
            for topic, msgtype, log, _, msg in messages:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=NOETIC)
                writer.write(conns[topic], log, NOETIC.serialize_ros1(msg, msgtype))
        return RecordedBag(path, kind, tuple(expected))
    plugin = StoragePlugin.SQLITE3 if kind in ("rosbag2_sqlite3", "bare_db3") else StoragePlugin.MCAP
    bag_dir = path if kind.startswith("rosbag2") else path.parent / f"{path.stem}_dir"
    with Writer2(bag_dir, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype, log, _, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=JAZZY, offered_qos_profiles=list(qos))
            writer.write(conns[topic], log, JAZZY.serialize_cdr(msg, msgtype))
    if kind.startswith("bare"):
        storage = next(bag_dir.glob("*.mcap" if plugin == StoragePlugin.MCAP else "*.db3"))
        storage.rename(path)
        for leftover in bag_dir.iterdir():
            leftover.unlink()
        bag_dir.rmdir()
    return RecordedBag(path, kind, tuple(expected))


def bag_path(tmp_path: Path, kind: str) -> Path:
    """Where a bag of ``kind`` goes inside ``tmp_path``."""
    suffix = {"bare_mcap": ".mcap", "bare_db3": ".db3", "rosbag1": ".bag"}.get(kind, "")
    return tmp_path / f"dive_{kind}{suffix}"


@pytest.fixture
def digest_of() -> Callable[[Path], str]:
    """:func:`tree_digest`, to prove an input was left untouched."""
    return tree_digest


@pytest.fixture
def recorded_bag(tmp_path: Path) -> Callable[..., RecordedBag]:
    """Factory: ``recorded_bag(kind, path=None, **options)`` writes a bag (see :func:`write_bag`),
    by default into ``tmp_path``; ``kind`` is one of :data:`BAG_KINDS`."""

    def factory(kind: str, *, path: Path | None = None, **options: Any) -> RecordedBag:
        return write_bag(path or bag_path(tmp_path, kind), kind, **options)

    return factory
