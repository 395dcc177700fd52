"""The ``caustic-ros`` command line.

Each sub-command lives in its own module with ``register(subparsers)``; modules keep
heavy imports (torch, rclpy) inside their run functions so that ``caustic-ros --help``
and the offline tools start fast and work without a ROS install. A module that is not
there yet is left out of the listing.

ROS arguments (``--ros-args -p name:=value -r from:=to ...``) follow ROS's own rules,
not argparse's: :func:`main` cuts them off at the first ``--ros-args`` and hands them
to the sub-command as ``args.ros_args``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from caustic_ros import __version__
from caustic_ros.errors import CausticError

#: Sub-command modules, in the order ``--help`` lists them.
COMMAND_MODULES = ("replay", "mask", "correct", "run", "synth", "train", "eval", "bench", "demo")
#: Sub-commands that take ROS arguments after ``--ros-args``; a sub-command module may also
#: say so itself with ``parser.set_defaults(takes_ros_args=True)``.
ROS_ARGS_COMMANDS = frozenset({"run"})
ROS_ARGS = "--ros-args"

DESCRIPTION = ("Caustic-aware perception for shallow-water imagery on ROS 2: sunlight caustics segmented in "
               "camera frames, caustic-free features and a stereo visual odometry on them, live (run) and in "
               "recorded rosbag2/MCAP/ROS 1 bags (replay); masks (mask) and keyframe-pair correction (correct) "
               "of image files; and the tools behind the model (synth, train, eval, bench, demo).")


def build_parser() -> argparse.ArgumentParser:
    """The ``caustic-ros`` parser with every sub-command whose module exists."""
    parser = argparse.ArgumentParser(prog="caustic-ros", description=DESCRIPTION)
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


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Cut ``argv`` at the first ``--ros-args``: (what argparse reads, the ROS arguments).

    The ROS part starts with ``--ros-args`` and runs to the end, as ``rclpy.init``
    takes it; it is empty when there is none. A ``--ros-args`` after ``--`` is an
    ordinary argument (a file of that name), as everything after ``--`` is to argparse.
    """
    argv = list(argv)
    for index, arg in enumerate(argv):
        if arg == "--":
            break
        if arg == ROS_ARGS:
            return argv[:index], argv[index:]
    return argv, []


def ros_args_commands(parser: argparse.ArgumentParser) -> list[str]:
    """The sub-commands of ``parser`` that take ROS arguments, in ``--help`` order."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return [name for name, sub in action.choices.items()
                    if name in ROS_ARGS_COMMANDS or sub.get_default("takes_ros_args")]
    return []


def _takes_ros_args(args: argparse.Namespace) -> bool:
    return args.command in ROS_ARGS_COMMANDS or bool(getattr(args, "takes_ros_args", False))


def main(argv: list[str] | None = None) -> int:
    """Run one sub-command; returns its exit status (2 for usage errors, 1 for a :class:`CausticError`)."""
    parser = build_parser()
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(own)
    args.ros_args = ros_args
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if ros_args and not _takes_ros_args(args):
        takers = " or ".join(f"caustic-ros {name}" for name in ros_args_commands(parser))
        print(f"caustic-ros {args.command}: error: {ROS_ARGS} is only taken by {takers}", file=sys.stderr)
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
