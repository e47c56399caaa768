"""`solve`: solve a .blend's active clip headless (or import tracks and solve), optionally set up
the capture scene, and save. Runs the same functions as the Solve Camera / Import Tracks /
Set Up Capture Scene operators."""

from pathlib import Path

from ..core.errors import InputError

NAME = "solve"
HELP = "solve the camera of a .blend's active clip with Blender's tracker (or from imported tracks)"


def add_arguments(parser):
    parser.add_argument("--blend", required=True, type=Path, help="the .blend to open")
    parser.add_argument("--clip", help="movie clip to solve (default: the scene's active clip)")
    parser.add_argument("--tracks", type=Path, help="import 2D tracks from this CSV/JSON file instead of tracking")
    parser.add_argument("--tripod", action="store_true", help="the camera only rotates")
    parser.add_argument("--focal", type=float, help="focal length in mm (known, or the start of the refinement)")
    parser.add_argument("--known-focal", action="store_true", help="do not refine the focal length")
    parser.add_argument("--keyframes", type=int, nargs=2, metavar=("A", "B"),
                        help="solve from these two frames (default: Blender chooses)")
    parser.add_argument("--target-error", type=float, default=0.3, help="clean and re-solve down to this (px)")
    parser.add_argument("--setup-scene", action="store_true", help="then run Set Up Capture Scene")
    parser.add_argument("--save", action="store_true", help="save the .blend in place")
    parser.add_argument("--output", type=Path, help="save to this .blend instead")


def run(args):
    import bpy

    from ..operators.camera import import_tracks, setup_scene, solve_clip

    if not args.blend.is_file():
        raise InputError(f"{args.blend}: no such .blend file")
    bpy.ops.wm.open_mainfile(filepath=str(args.blend.resolve()))
    context = bpy.context
    scene = context.scene
    if args.clip:
        clip = bpy.data.movieclips.get(args.clip)
        if clip is None:
            raise InputError(f"no movie clip named {args.clip!r} in {args.blend}")
        scene.active_clip = clip
    if scene.active_clip is None:
        raise InputError(f"{args.blend}: the scene has no active movie clip")
    settings = scene.contour_mocap_camera
    settings.tripod = args.tripod
    settings.refine_focal = not args.known_focal
    if args.focal is not None:
        settings.focal_length = args.focal
    if args.keyframes is not None:
        settings.auto_keyframes = False
        settings.keyframe_a, settings.keyframe_b = args.keyframes
    report = lambda level, message: print(f"{level.lower()}: {message}")  # noqa: E731
    if args.tracks is not None:
        count, error = import_tracks(context, scene.active_clip, args.tracks, settings,
                                     target_error=args.target_error, report=report)
        print(f"imported {count} tracks")
    else:
        error = solve_clip(context, scene.active_clip, settings, target_error=args.target_error, report=report)
    print(f"solve error: {error:.4f} px")
    if args.setup_scene:
        setup_scene(context, scene.active_clip)
    if args.output is not None:
        bpy.ops.wm.save_as_mainfile(filepath=str(args.output.resolve()))
    elif args.save:
        bpy.ops.wm.save_mainfile()
    return 0
