"""Entry point of tools/contour-mocap: registers the extension in a bpy-module session, then runs
the command line exactly as Blender's `-c contour_mocap` would (a bpy-module process cannot parse -c)."""

import sys

import bpy  # noqa: F401  (the bpy module must load before the extension registers)

import contour_mocap
from contour_mocap import cli

if __name__ == "__main__":
    contour_mocap.register()
    sys.exit(cli.main(sys.argv[1:]))
