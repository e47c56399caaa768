"""`track` and `propagate`: Track Forward and Propagate Correction on a .blend, headless (the
same operators as the buttons). The last line printed is a JSON summary with the flagged frames."""

from ..core.errors import InputError
from ..core.track_run import SOLVERS
from .blend_session import add_blend_arguments, finish, open_blend, run_operator

NAME = "track"
HELP = "track the reference model forward from a frame, keying every frame (Track Forward)"


def add_arguments(parser):
    add_blend_arguments(parser)
    parser.add_argument("--start", type=int, help="the frame whose pose tracking starts from (default: current)")
    parser.add_argument("--end", type=int, help="the last frame to track (default: the clip's end)")
    add_tracker_arguments(parser)


def add_tracker_arguments(parser):
    """The tracker and its motion options, shared by `track` and `propagate`."""
    parser.add_argument("--solver", choices=list(SOLVERS), default=next(iter(SOLVERS)),
                        help="the tracker (default: %(default)s)")
    parser.add_argument("--no-turns", dest="turns", action="store_false",
                        help="keep the body from turning about the vertical (silhouette tracker)")
    parser.add_argument("--no-depth", dest="depth", action="store_false",
                        help="keep the body from moving towards or away from the camera (silhouette tracker)")
    parser.add_argument("--leg-abduction", action="store_true",
                        help="let the legs swing sideways out of the motion plane (silhouette tracker)")
    parser.add_argument("--no-relabel", dest="relabel_legs", action="store_false",
                        help="keep each frame's leg labels as tracked instead of choosing them over the whole run "
                             "(silhouette tracker)")


def tracker_options(args):
    """The tracking operators' keyword arguments for the tracker options."""
    return {"solver": args.solver, "turns": args.turns, "depth": args.depth, "leg_abduction": args.leg_abduction,
            "relabel_legs": args.relabel_legs}


def _summary(context, operation):
    from ..operators.tracking import LAST_RUN, flagged_frames

    timing = dict(context.scene.get(LAST_RUN, {}))
    return {"command": operation, "frame": context.scene.frame_current, "flagged": flagged_frames(context.scene),
            "frames": timing.get("frames", 0), "seconds": timing.get("seconds"),
            "tracker_seconds": timing.get("tracker_seconds"), "relabelled": list(timing.get("relabelled", []))}


def run(args):
    import bpy

    context = open_blend(args)
    scene = context.scene
    if args.start is not None:
        scene.frame_set(args.start)
    count = 0
    if args.end is not None:
        count = args.end - scene.frame_current
        if count < 1:
            raise InputError(f"--end {args.end} is not after the start frame {scene.frame_current}")
    run_operator(bpy.ops.contour_mocap.track_forward, frame_count=count, **tracker_options(args))
    return finish(args, _summary(context, NAME))
