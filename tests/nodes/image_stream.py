"""Send or count a stream of camera images over real DDS, one process per side.

Used by the live QoS tests and to measure transports by hand::

    python tests/nodes/image_stream.py receive --topic /cam/image_raw --count 150 &
    python tests/nodes/image_stream.py send --topic /cam/image_raw --count 150 --rate 30 \\
        --width 1280 --height 960

Each side prints one JSON line. Frames carry their index in ``header.stamp.nanosec`` and
``header.frame_id``, so the receiver counts distinct frames, not messages.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def make_qos(reliability: str, depth: int) -> object:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    policy = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=policy)


def send(args: argparse.Namespace) -> dict[str, object]:
    import rclpy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node("image_stream_sender")
    publisher = node.create_publisher(Image, args.topic, make_qos(args.reliability, args.depth))
    deadline = time.monotonic() + args.match_timeout
    while publisher.get_subscription_count() < args.subscribers and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    matched = publisher.get_subscription_count()
    rng = np.random.default_rng(0)
    payload = rng.integers(0, 255, args.height * args.width * 3, dtype=np.uint8).tobytes()
    period = 1.0 / args.rate
    start = time.monotonic()
    for index in range(args.count):
        msg = Image(height=args.height, width=args.width, encoding="bgr8", is_bigendian=0, step=args.width * 3)
        msg.header.stamp.sec = 1
        msg.header.stamp.nanosec = index
        msg.header.frame_id = f"frame{index}"
        msg.data = payload
        publisher.publish(msg)
        delay = start + (index + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    # Keep the writer alive so that reliable repairs of the last frames can still happen.
    linger_until = time.monotonic() + args.linger
    while time.monotonic() < linger_until:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    return {"side": "send", "sent": args.count, "matched": matched, "seconds": round(elapsed, 3),
            "achieved_hz": round(args.count / elapsed, 2)}


def receive(args: argparse.Namespace) -> dict[str, object]:
    import rclpy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node("image_stream_receiver")
    seen: set[int] = set()
    first_last: list[float] = []
    sizes_ok = [True]

    def on_image(msg: Image) -> None:
        seen.add(int(msg.header.stamp.nanosec))
        first_last.append(time.monotonic())
        sizes_ok[0] &= len(msg.data) == msg.height * msg.step

    node.create_subscription(Image, args.topic, on_image, make_qos(args.reliability, args.depth))
    print(json.dumps({"side": "receive", "ready": True}), flush=True)
    deadline = time.monotonic() + args.timeout
    while len(seen) < args.count and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if first_last and time.monotonic() - first_last[-1] > args.idle_timeout:
            break
    node.destroy_node()
    rclpy.try_shutdown()
    span = first_last[-1] - first_last[0] if len(first_last) > 1 else 0.0
    missing = sorted(set(range(args.count)) - seen)
    return {"side": "receive", "received": len(seen), "expected": args.count, "messages": len(first_last),
            "missing": missing[:20],
            "sizes_ok": sizes_ok[0], "rate_hz": round((len(first_last) - 1) / span, 2) if span else 0.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("side", choices=("send", "receive"))
    parser.add_argument("--topic", default="/stream/image_raw")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--reliability", choices=("reliable", "best_effort"), default="reliable")
    parser.add_argument("--depth", type=int, default=10)
    parser.add_argument("--subscribers", type=int, default=1, help="sender waits for this many matches")
    parser.add_argument("--match-timeout", type=float, default=10.0)
    parser.add_argument("--linger", type=float, default=1.0)
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--idle-timeout", type=float, default=3.0)
    args = parser.parse_args(argv)
    result = send(args) if args.side == "send" else receive(args)
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
