"""Headless commands. Each module defines NAME, HELP, add_arguments(parser) and run(args) -> int;
COMMANDS fixes the order in which `--help` lists them."""

from . import bench, fit, propagate, segment, solve, track

COMMANDS = (solve, segment, fit, track, propagate, bench)
