"""The package's shape: core never pulls in Blender, and the extension registers in bpy."""

import subprocess
import sys


def test_importing_core_does_not_import_bpy():
    code = (
        "import sys, importlib, pkgutil, contour_mocap.core as core\n"
        "for m in pkgutil.iter_modules(core.__path__):\n"
        "    importlib.import_module('contour_mocap.core.' + m.name)\n"
        "bad = sorted(n for n in sys.modules if n.split('.')[0] in ('bpy', 'mathutils', 'bmesh'))\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_cli_help_lists_commands(tmp_path):
    from pathlib import Path
    launcher = Path(__file__).resolve().parent.parent / "tools" / "contour-mocap"
    result = subprocess.run([str(launcher), "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "usage: contour-mocap" in result.stdout
