"""Headless commands. Each module defines NAME, HELP, add_arguments(parser) and run(args) -> int;
COMMANDS fixes the order in which `--help` lists them."""

from . import bench, segment, solve

COMMANDS = (solve, segment, bench)
