"""`fit`: Fit Initial Pose on one frame of a .blend, headless (the same operator as the button)."""

from .blend_session import add_blend_arguments, finish, open_blend, run_operator

NAME = "fit"
HELP = "fit the reference model to the subject's mask on one frame (Fit Initial Pose)"


def add_arguments(parser):
    add_blend_arguments(parser)
    parser.add_argument("--frame", type=int, help="the frame to fit (default: the file's current frame)")
    parser.add_argument("--no-bone-scales", action="store_true", help="pose only, keep bone lengths")
    parser.add_argument("--no-pins", action="store_true", help="ignore clip tracks named after bones")


def run(args):
    import bpy

    context = open_blend(args)
    if args.frame is not None:
        context.scene.frame_set(args.frame)
    run_operator(bpy.ops.contour_mocap.fit_initial_pose, fit_bone_scales=not args.no_bone_scales,
                 use_pins=not args.no_pins)
    return finish(args, {"frame": context.scene.frame_current})
