"""`propagate`: Propagate Correction from an artist-keyed frame of a .blend, headless."""

from .blend_session import add_blend_arguments, finish, open_blend, run_operator
from .track import _summary, add_tracker_arguments, tracker_options

NAME = "propagate"
HELP = "re-track forward and backward from a corrected, keyed frame (Propagate Correction)"


def add_arguments(parser):
    add_blend_arguments(parser)
    parser.add_argument("--frame", type=int, help="the corrected frame (default: the file's current frame)")
    parser.add_argument("--frames", type=int, default=0, help="at most this many frames each way (0: up to the neighbouring corrections)")
    add_tracker_arguments(parser)


def run(args):
    import bpy

    context = open_blend(args)
    if args.frame is not None:
        context.scene.frame_set(args.frame)
    run_operator(bpy.ops.contour_mocap.propagate_correction, frame_count=args.frames, **tracker_options(args))
    return finish(args, _summary(context, NAME))
