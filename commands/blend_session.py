"""What the .blend-based commands share: open the file (or use the one Blender was started
with), pick the reference armature, run an operator as the buttons do, save."""

import json
from pathlib import Path

from ..core.errors import InputError


def add_blend_arguments(parser):
    parser.add_argument("--blend", type=Path,
                        help="the .blend to open (default: the file Blender was started with, `blender -b file.blend`)")
    parser.add_argument("--armature", help="the reference armature (default: the active one, or the only one)")
    parser.add_argument("--save", action="store_true", help="save the .blend in place afterwards")


def open_blend(args):
    import bpy

    if args.blend is not None:
        if not args.blend.is_file():
            raise InputError(f"{args.blend}: no such .blend file")
        bpy.ops.wm.open_mainfile(filepath=str(args.blend.resolve()))
    elif not bpy.data.filepath:
        raise InputError("no .blend is open: pass --blend FILE (or start Blender with the file)")
    context = bpy.context
    if args.armature:
        armature = context.scene.objects.get(args.armature)
        if armature is None or armature.type != "ARMATURE":
            raise InputError(f"no armature named {args.armature!r} in the scene")
        context.view_layer.objects.active = armature
    return context


def run_operator(operator, **properties):
    """Run an operator the way a button does; its error report becomes the command's error."""
    try:
        result = operator(**properties)
    except RuntimeError as error:   # bpy.ops raises the operator's ERROR report
        raise InputError(str(error).strip().removeprefix("Error: ").strip()) from None
    if result != {"FINISHED"}:
        raise InputError(f"{operator.idname_py()} did not finish ({', '.join(sorted(result))})")


def finish(args, summary):
    """Save when asked; print the one-line JSON summary last."""
    import bpy

    if args.save:
        bpy.ops.wm.save_mainfile()
    print(json.dumps(summary))
    return 0
