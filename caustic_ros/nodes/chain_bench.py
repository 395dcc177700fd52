"""The whole live chain under load: a stereo driver through ``caustic-ros run``, measured over real DDS.

:func:`measure_chain` renders a stereo dive once, starts ``caustic-ros run`` (masks,
features and odometry in one process, the masks handed over in process) in its own
process, as an integrator runs it, and a *driver* process (``python -m
caustic_ros.nodes.chain_bench``) that plays the stereo camera: it publishes
``/stereo/{left,right}/image_raw`` (bgr8) and ``camera_info`` at camera rate with the
case's reliability and counts the ``/stereo/features`` and ``/stereo/odometry`` that come
back, each pair's latency taken from the moment the driver published it. As the mask
node's load test does, the clock starts once discovery is done both ways: the driver's
publishers have matched, the chain's outputs are there and the chain has heard the driver's
camera_info (it comes at camera rate before the first image). The chain's own
``/diagnostics`` say where the pairs that got no answer went. With ``restarts`` the driver
plays the dive again with stamps that start over, as a bag played in a loop or a simulator
reset does. ``caustic-ros bench`` runs it at the issue's rates.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CAMERAS = ("/stereo/left", "/stereo/right")
#: Stamps of the first pass (s): a dive in the middle of a day's clock, as a bag's are.
FIRST_STAMP_S = 5000.0
#: Diagnostics counters of what the chain received and of what got no answer, and why.
_LOSS_KEYS = re.compile(r"^(frames_received|inputs_received|frames_dropped_\w+|inputs_dropped_\w+|\w+_rejected|"
                        r"\w+_failed)$")


@dataclasses.dataclass(frozen=True)
class ChainCase:
    """One measured run of the chain.

    Attributes:
        width, height: frame size (bgr8).
        rate_hz: stereo pairs per second.
        pairs: stereo pairs of one pass of the dive.
        passes: how often the dive is played; every pass after the first starts its stamps
            over at those of the first (a time jump back).
        reliability: what the driver's publishers offer (``reliable``/``best_effort``).
        driver_profile: the driver uses the shipped Fast DDS profile too.
        model_path: the chain's ``model_path`` (empty: the shipped model).
        threads: the chain's onnxruntime ``threads`` (0: onnxruntime's choice).
        family, seed: the rendered dive.
        node_parameters: further ``name:=value`` parameters of the chain.
    """

    width: int = 640
    height: int = 480
    rate_hz: float = 10.0
    pairs: int = 50
    passes: int = 1
    reliability: str = "reliable"
    driver_profile: bool = False
    model_path: str = ""
    threads: int = 0
    family: str = "mixed_bright"
    seed: int = 7
    node_parameters: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        profile = "shipped profile" if self.driver_profile else "no profile"
        restart = f", {self.passes} passes with stamps starting over" if self.passes > 1 else ""
        return (f"{self.width}x{self.height} stereo at {self.rate_hz:g} Hz, {self.pairs} pairs, driver "
                f"{self.reliability} ({profile}){restart}")


@dataclasses.dataclass(frozen=True)
class ChainResult:
    """What one run measured.

    Attributes:
        case: the run.
        sent: stereo pairs published (all passes).
        features: pairs whose ``/stereo/features`` came back.
        odometry: pairs whose ``/stereo/odometry`` came back.
        answered_per_pass: pairs with odometry back, per pass.
        latency_median_ms, latency_p95_ms, latency_max_ms: odometry back after the pair was
            published (None: nothing came back).
        losses: per node status, the diagnostics counters of inputs that got no answer.
        odometry_counts: the odometry's own counters from the diagnostics.
        load: the machine's 1-minute load average before and after the run.
    """

    case: ChainCase
    sent: int
    features: int
    odometry: int
    answered_per_pass: tuple[int, ...]
    latency_median_ms: float | None
    latency_p95_ms: float | None
    latency_max_ms: float | None
    losses: dict[str, dict[str, int]]
    odometry_counts: dict[str, str]
    load: tuple[float, float]

    @property
    def answered_percent(self) -> float:
        return 100.0 * self.odometry / self.sent if self.sent else 0.0

    @property
    def lost_in_transport(self) -> int:
        """Camera frames the driver published that the mask node never received."""
        received = sum(counters.get("frames_received", 0) for name, counters in self.losses.items()
                       if name.startswith("caustic_mask_node"))
        return 2 * self.sent - received

    def lines(self) -> tuple[str, ...]:
        latency = ("n/a" if self.latency_median_ms is None else
                   f"median {self.latency_median_ms:.0f} ms, p95 {self.latency_p95_ms:.0f} ms, "
                   f"max {self.latency_max_ms:.0f} ms")
        passes = (" (per pass: " + ", ".join(f"{n}/{self.case.pairs}" for n in self.answered_per_pass) + ")"
                  if len(self.answered_per_pass) > 1 else "")
        lines = [f"{self.case.label}: {self.odometry}/{self.sent} pairs answered with odometry "
                 f"({self.answered_percent:.1f} %){passes}, {self.features} with features; latency {latency}; "
                 f"load {self.load[0]:.2f} before, {self.load[1]:.2f} after"]
        lines.append(f"  frames lost in transport (published, never received): {self.lost_in_transport}")
        for name, counters in sorted(self.losses.items()):
            shown = ", ".join(f"{key} {value}" for key, value in sorted(counters.items())
                              if value and not key.endswith("_received"))
            lines.append(f"  {name}: {shown or 'nothing dropped'}")
        if self.odometry_counts:
            lines.append("  odometry: " + ", ".join(f"{k} {v}" for k, v in sorted(self.odometry_counts.items())))
        return tuple(lines)

    def report(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {"answered_percent": self.answered_percent, "label": self.case.label,
                                           "lost_in_transport": self.lost_in_transport}


def render_dive(case: ChainCase, path: Path) -> Path:
    """Render the case's stereo dive into ``path`` (an ``.npz``) for the driver; returns ``path``."""
    import numpy as np

    from caustic_ros.evaluation.stereo_sequences import stereo_sequence
    from caustic_ros.io.camera_model import camera_info_fields

    sequence = stereo_sequence(case.family, seconds=(case.pairs - 1) / case.rate_hz, seed=case.seed,
                               rate_hz=case.rate_hz, size=(case.width, case.height))
    left, right = [], []
    for sample in sequence:
        left.append(sample.left.image)
        right.append(sample.right.image)
    infos = {}
    for name, model in (("left", sequence.left_camera), ("right", sequence.right_camera)):
        fields = camera_info_fields(model)
        infos[name] = json.dumps({"height": fields.height, "width": fields.width,
                                  "distortion_model": fields.distortion_model, "d": list(fields.d),
                                  "k": list(fields.k), "r": list(fields.r), "p": list(fields.p)})
    np.savez(path, left=np.stack(left), right=np.stack(right), left_info=infos["left"], right_info=infos["right"])
    return path


def measure_chain(case: ChainCase, *, domain_id: int | None = None, dive: Path | None = None) -> ChainResult:
    """Run the chain end to end (about ``pairs * passes / rate_hz`` + 20 s, plus the render
    when ``dive`` is not given: 0.1-0.3 s per 640x480 frame)."""
    from caustic_ros.nodes.dds_profile import PROFILE_ENV_VARS, apply_fastdds_profile

    domain_id = domain_id if domain_id is not None else 100 + os.getpid() % 100
    base = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")
    base.pop("ROS_LOCALHOST_ONLY", None)
    for name in PROFILE_ENV_VARS:
        base.pop(name, None)
    driver_env = dict(base)
    if case.driver_profile:
        apply_fastdds_profile(driver_env)
    with tempfile.TemporaryDirectory() as tmp:
        dive = dive if dive is not None else render_dive(case, Path(tmp) / "dive.npz")
        node_command = [sys.executable, "-c", "import sys; from caustic_ros.cli import main; sys.exit(main())",
                        "run", "--ros-args", "-p", f"threads:={case.threads}"]
        if case.model_path:
            node_command += ["-p", f"model_path:={case.model_path}"]
        for parameter in case.node_parameters:
            node_command += ["-p", parameter]
        log_path = Path(tmp) / "run.log"
        load_before = os.getloadavg()[0]
        with log_path.open("w") as log:
            node = subprocess.Popen(node_command, env=base, stdout=log, stderr=subprocess.STDOUT)
            driver_command = [sys.executable, "-m", "caustic_ros.nodes.chain_bench", "--dive", str(dive),
                              "--rate", str(case.rate_hz), "--passes", str(case.passes),
                              "--reliability", case.reliability]
            try:
                driver = subprocess.run(driver_command, env=driver_env, stdout=subprocess.PIPE, text=True,
                                        timeout=120 + 2 * case.pairs * case.passes / case.rate_hz, check=False)
            finally:
                node.terminate()
                try:
                    node.wait(15)
                except subprocess.TimeoutExpired:
                    node.kill()
                    node.wait(5)
        load_after = os.getloadavg()[0]
        lines = [line for line in driver.stdout.splitlines() if line.startswith("{")]
        if driver.returncode != 0 or not lines:
            msg = f"the driver process failed ({driver.returncode}) on {case.label}: {log_path.read_text()[-2000:]}"
            raise RuntimeError(msg)
    record = json.loads(lines[-1])
    return ChainResult(case=case, sent=record["sent"], features=record["features"], odometry=record["odometry"],
                       answered_per_pass=tuple(record["answered_per_pass"]),
                       latency_median_ms=record["latency_median_ms"], latency_p95_ms=record["latency_p95_ms"],
                       latency_max_ms=record["latency_max_ms"], losses=record["losses"],
                       odometry_counts=record["odometry_counts"], load=(load_before, load_after))


def _driver(args: argparse.Namespace) -> dict[str, Any]:
    """The camera side: stream the dive, count features and odometry back, read the chain's counters."""
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image, PointCloud

    dive = np.load(args.dive)
    images = {CAMERAS[0]: dive["left"], CAMERAS[1]: dive["right"]}
    infos = {CAMERAS[0]: json.loads(str(dive["left_info"])), CAMERAS[1]: json.loads(str(dive["right_info"]))}
    pairs = int(images[CAMERAS[0]].shape[0])

    rclpy.init(args=[])
    node = rclpy.create_node("caustic_chain_driver")
    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
    image_qos = qos_profile_sensor_data if args.reliability == "best_effort" else reliable
    image_publishers = {camera: node.create_publisher(Image, f"{camera}/image_raw", image_qos) for camera in CAMERAS}
    info_publishers = {camera: node.create_publisher(CameraInfo, f"{camera}/camera_info", image_qos)
                       for camera in CAMERAS}
    # Stamp (ns) -> (pass, monotonic time the pair was published); a pass restarts the stamps,
    # so answers are matched to the pass being played or the one before it.
    sent_at: dict[tuple[int, int], float] = {}
    sent_wall: dict[tuple[int, int], float] = {}
    current_pass = [0]
    features: set[tuple[int, int]] = set()
    odometry: dict[tuple[int, int], float] = {}
    diagnostics: list[Any] = []

    def key_of(msg: Any) -> tuple[int, int] | None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        for pass_index in (current_pass[0], current_pass[0] - 1):
            if (pass_index, stamp) in sent_at:
                return pass_index, stamp
        return None

    def on_features(msg: PointCloud) -> None:
        key = key_of(msg)
        if key is not None:
            features.add(key)

    def on_odometry(msg: Odometry) -> None:
        key = key_of(msg)
        if key is not None and key not in odometry:
            odometry[key] = time.monotonic() - sent_at[key]

    node.create_subscription(PointCloud, "/stereo/features", on_features, reliable)
    node.create_subscription(Odometry, "/stereo/odometry", on_odometry, reliable)
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable)
    messages = {}
    for camera in CAMERAS:
        frames = images[camera]
        msgs = []
        for index in range(pairs):
            frame = np.ascontiguousarray(frames[index])
            msg = Image(height=frame.shape[0], width=frame.shape[1], encoding="bgr8", is_bigendian=0,
                        step=frame.shape[1] * 3)
            msg.data = frame.tobytes()
            msg.header.frame_id = camera.strip("/").replace("/", "_") + "_optical"
            msgs.append(msg)
        messages[camera] = msgs
    info_messages = {}
    for camera in CAMERAS:
        fields = infos[camera]
        info = CameraInfo(height=fields["height"], width=fields["width"],
                          distortion_model=fields["distortion_model"], d=fields["d"], k=fields["k"],
                          r=fields["r"], p=fields["p"])
        info.header.frame_id = camera.strip("/").replace("/", "_") + "_optical"
        info_messages[camera] = info

    # Both directions matched before the clock starts, so that discovery is not counted as loss.
    # A chain that advertises its outputs only with its first answer is given 10 s for them.
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in [*image_publishers.values(), *info_publishers.values()]):
        rclpy.spin_once(node, timeout_sec=0.1)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not (node.count_publishers("/stereo/odometry")
                                               and node.count_publishers("/stereo/features")):
        rclpy.spin_once(node, timeout_sec=0.1)
    # And the chain has heard camera_info (as drivers do, it comes at camera rate): a newly
    # matched reader's first sample can wait a second for its repair (measured here: 0.9 s),
    # which is discovery, not the chain's speed.
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and not _calibrated(diagnostics):
        for camera in CAMERAS:
            info = info_messages[camera]
            info.header.stamp.sec, info.header.stamp.nanosec = divmod(int(FIRST_STAMP_S * 1e9) - 10**9, 10**9)
            info_publishers[camera].publish(info)
        end = time.monotonic() + 0.1
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.02)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)

    period_ns = int(round(1e9 / args.rate))
    start = time.monotonic()
    for pass_index in range(args.passes):
        current_pass[0] = pass_index
        for index in range(pairs):
            due = start + (pass_index * pairs + index) / args.rate
            while time.monotonic() < due:
                rclpy.spin_once(node, timeout_sec=max(0.0, min(0.005, due - time.monotonic())))
            stamp_ns = int(FIRST_STAMP_S * 1e9) + index * period_ns
            sec, nanosec = divmod(stamp_ns, 10**9)
            sent_at[(pass_index, stamp_ns)] = time.monotonic()
            sent_wall[(pass_index, stamp_ns)] = time.time()
            for camera in CAMERAS:
                info = info_messages[camera]
                info.header.stamp.sec, info.header.stamp.nanosec = sec, nanosec
                info_publishers[camera].publish(info)
            for camera in CAMERAS:
                msg = messages[camera][index]
                msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
                image_publishers[camera].publish(msg)
    last_change, answered = time.monotonic(), len(odometry)
    while time.monotonic() - last_change < 4.0 and len(odometry) < len(sent_at):
        rclpy.spin_once(node, timeout_sec=0.05)
        if len(odometry) != answered:
            last_change, answered = time.monotonic(), len(odometry)
    before = len(diagnostics)
    end = time.monotonic() + 3.0
    while time.monotonic() < end and len(diagnostics) < before + 2:
        rclpy.spin_once(node, timeout_sec=0.05)
    latest: dict[str, dict[str, str]] = {}
    for array in diagnostics:
        for status in array.status:
            latest[status.name] = {kv.key: kv.value for kv in status.values}
    node.destroy_node()
    rclpy.try_shutdown()
    if args.events is not None:
        with args.events.open("w") as events:
            for (pass_index, stamp), wall in sorted(sent_wall.items(), key=lambda item: item[1]):
                answer = odometry.get((pass_index, stamp))
                events.write(json.dumps({"pass": pass_index, "stamp_ns": stamp, "sent_wall": wall,
                                         "features": (pass_index, stamp) in features,
                                         "odometry_latency_s": answer}) + "\n")
    losses = {name: {key: int(value) for key, value in values.items()
                     if _LOSS_KEYS.search(key) and value.isdigit()} for name, values in latest.items()}
    odometry_counts = {key.removeprefix("odometry."): value for values in latest.values()
                       for key, value in values.items()
                       if key.startswith("odometry.") and key.split(".")[1] in
                       ("pairs", "tracked", "lost", "reinitialised", "time_jumps", "resets")}
    ordered = sorted(odometry.values())
    return {
        "sent": len(sent_at), "features": len(features), "odometry": len(odometry),
        "answered_per_pass": [sum(1 for p, _ in odometry if p == pass_index) for pass_index in range(args.passes)],
        "latency_median_ms": 1e3 * statistics.median(ordered) if ordered else None,
        "latency_p95_ms": 1e3 * ordered[max(0, int(round(0.95 * len(ordered))) - 1)] if ordered else None,
        "latency_max_ms": 1e3 * ordered[-1] if ordered else None,
        "losses": losses, "odometry_counts": odometry_counts,
    }


def _calibrated(diagnostics: list[Any]) -> bool:
    """Whether the feature node's latest status says every camera of the rig had a camera_info."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name.startswith("caustic_feature_node"):
                return any(kv.key == "calibrated" and kv.value == "true" for kv in status.values)
    return False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="the camera side of caustic-ros bench's chain load test")
    parser.add_argument("--dive", type=Path, required=True, help="the rendered dive (render_dive)")
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--passes", type=int, default=1)
    parser.add_argument("--reliability", choices=("reliable", "best_effort"), default="reliable")
    parser.add_argument("--events", type=Path, default=None,
                        help="also write each pair's publish time (wall clock) and answer here, one JSON a line")
    print(json.dumps(_driver(parser.parse_args(argv))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
