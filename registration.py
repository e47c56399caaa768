"""Registers the extension's modules in order and unregisters them in reverse (as Rigify does)."""

import bpy

from . import properties, cli
from .operators import MODULES as OPERATOR_MODULES
from .panels import MODULES as PANEL_MODULES

_MODULES = (properties, *OPERATOR_MODULES, *PANEL_MODULES)
_cli_handle = None


def register():
    global _cli_handle
    for module in _MODULES:
        module.register()
    _cli_handle = bpy.utils.register_cli_command("contour_mocap", cli.main)


def unregister():
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    for module in reversed(_MODULES):
        module.unregister()
