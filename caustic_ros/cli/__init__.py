"""The ``caustic-ros`` command line.

Each sub-command lives in its own module with ``register(subparsers)``; modules keep
heavy imports (torch, rclpy) inside their run functions so that ``caustic-ros --help``
and the offline tools start fast and work without a ROS install.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from caustic_ros import __version__
from caustic_ros.errors import CausticError

#: Sub-command modules, in the order ``--help`` lists them.
COMMAND_MODULES = ("replay", "mask", "correct", "run", "synth", "train", "eval", "bench", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="caustic-ros", description="Caustic masks, masked features, "
                                     "odometry and correction for shallow-water imagery.")
    parser.add_argument("--version", action="version", version=f"caustic-ros {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"caustic_ros.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"caustic_ros.cli.{name}":
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CausticError as exc:
        print(f"caustic-ros {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"caustic-ros {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
