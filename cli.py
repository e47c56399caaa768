"""The headless command line, shared by `blender -b -c contour_mocap ...` and tools/contour-mocap.

Blender passes the arguments after the command id; main() returns the exit status. Failures the
user can cause print one line `contour_mocap: error: ...` and return 1, never a traceback.
"""

import argparse
import sys

from .commands import COMMANDS
from .core.errors import ContourMocapError


def build_parser():
    parser = argparse.ArgumentParser(
        prog="contour-mocap",
        description="Contour Mocap: keyframed skeletal animation of an animal from one video.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="<command>")
    for command in COMMANDS:
        sub = subparsers.add_parser(command.NAME, help=command.HELP, description=command.HELP)
        command.add_arguments(sub)
        sub.set_defaults(run=command.run)
    return parser


def main(argv=None):
    parser = build_parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    except SystemExit as exit_request:  # --help, or argparse's own usage error
        return exit_request.code if isinstance(exit_request.code, int) else 2
    if getattr(args, "run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except ContourMocapError as error:
        print(f"contour_mocap: error: {error}", file=sys.stderr)
        return 1
