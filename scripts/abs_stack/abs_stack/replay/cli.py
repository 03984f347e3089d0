"""The command line of replay and re-simulation (``scripts/replay.sh``, :mod:`abs_stack.replay`)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import rclpy

from abs_graph.signal_stop import SignalStop
from abs_stack.bag_reader import BagError
from abs_stack.parameter_file import UsageError
from abs_stack.replay.bag import open_bag
from abs_stack.replay.play import play
from abs_stack.replay.resim import resim

EXIT_BAD_INPUT = 2


#: Defaults of the options that belong to one mode only (None in the parser, so that main() can
#: tell an option given for the wrong mode).
OPTION_DEFAULTS = {"rate": 1.0, "start_offset": 0.0, "wait_for_subscribers": 0,
                   "answer_timeout": 5.0}


def non_negative_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def parser() -> argparse.ArgumentParser:
    result = argparse.ArgumentParser(
        prog="replay.sh", description="Replay a recorded ABS run, or re-simulate the estimator, "
        "mapping and controller on its wheel_state (--resim).",
        epilog="Exit codes: 0 done (replay also after Ctrl-C; resim: every sample answered), "
        "1 failure while running, 2 bad input, 130/143 resim interrupted by SIGINT/SIGTERM.")
    result.add_argument("bag", type=Path, help="rosbag2 directory (or a single .mcap file)")
    result.add_argument("--rate", type=positive_float,
                        help="sim seconds per wall second (default 1)")
    result.add_argument("--topics", nargs="+", metavar="T",
                        help="publish only these topics (with or without the leading '/'; include "
                        "/clock for nodes on sim time)")
    result.add_argument("--loop", action="store_true",
                        help="start over at the end, until Ctrl-C (stamps then go backwards)")
    result.add_argument("--start-offset", type=non_negative_float, metavar="S",
                        help="skip the first S seconds of sim time (default 0)")
    result.add_argument("--wait-for-subscribers", type=non_negative_int, metavar="N",
                        help="before the first message, wait for N matched subscribers on "
                        "every published topic (default 0)")
    result.add_argument("--start-timeout", type=positive_float, default=30.0, metavar="S",
                        help="wall time to wait for the subscribers (replay) or for the nodes "
                        "to be up and matched (resim), s (default 30)")
    resim_group = result.add_argument_group("re-simulation")
    resim_group.add_argument("--resim", action="store_true",
                             help="feed the recorded wheel_state to fresh estimator, mapping and "
                             "controller nodes in lockstep and compare their outputs")
    resim_group.add_argument("--out", type=Path, metavar="DIR",
                             help="output directory: bag/, logs/, resim_report.json (default "
                             "runs/<timestamp>-resim)")
    resim_group.add_argument("--ros-args-file", type=Path, metavar="YAML",
                             help="ROS parameter file for the nodes (node names or /**, as for "
                             "run_stack.sh), applied after the shipped ones")
    resim_group.add_argument("--answer-timeout", type=positive_float, metavar="S",
                             help="wall time a sample waits for its answers, s (default 5)")
    return result


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    replay_only = [flag for flag, value in (
        ("--rate", args.rate), ("--topics", args.topics), ("--loop", args.loop or None),
        ("--start-offset", args.start_offset),
        ("--wait-for-subscribers", args.wait_for_subscribers)) if value is not None]
    resim_only = [flag for flag, value in (
        ("--out", args.out), ("--ros-args-file", args.ros_args_file),
        ("--answer-timeout", args.answer_timeout)) if value is not None]
    try:
        if args.resim and replay_only:
            raise UsageError(f"{', '.join(replay_only)}: not with --resim (it feeds every "
                             "wheel_state sample, in lockstep)")
        if not args.resim and resim_only:
            raise UsageError(f"{', '.join(resim_only)}: only with --resim")
        for name, default in OPTION_DEFAULTS.items():
            if getattr(args, name) is None:
                setattr(args, name, default)
        with SignalStop() as stop, open_bag(args.bag) as reader:
            if args.resim:
                return resim(reader, args.bag, args, argv, stop)
            return play(reader, args, argv, stop.event)
    except (BagError, UsageError) as error:
        print(f"replay: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
