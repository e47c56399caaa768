"""`segment`: cut the subject out of every frame of a folder of images or a video, headless.

The first frame's mask comes from a PNG; the rest propagate from it (core.segment). One mask PNG
per frame goes to OUT, named after the frame's image (`%05d.png` for a video); 255 = subject.
The last line printed is one JSON object: frames, seconds, fps, flagged (frame indices).
"""

import json
from pathlib import Path

from ..core.errors import InputError
from ..core.frames import FrameSource
from ..core.segment import REFINE_CUTS, SegmentSettings, check_key_mask
from ..core.segment_cache import MaskCache, read_mask
from ..core.segment_run import SegmentRun

NAME = "segment"
HELP = "segment the subject in every frame of an image folder or video from a first-frame mask"


def add_arguments(parser):
    parser.add_argument("--frames", required=True, type=Path, help="folder of images (sorted by name) or a video file")
    parser.add_argument("--init-mask", required=True, type=Path, help="PNG mask of the start frame (non-zero = subject)")
    parser.add_argument("--out", required=True, type=Path, help="folder for the mask PNGs")
    parser.add_argument("--start", type=int, default=0, help="first frame index (0-based; the init mask's frame)")
    parser.add_argument("--end", type=int, help="last frame index, inclusive (default: the last frame)")
    parser.add_argument("--exclude-mask", type=Path,
                        help="region of the start frame left out of the translation masks (e.g. the tail); "
                             "writes OUT/translation/ too")
    parser.add_argument("--work-scale", type=float, default=SegmentSettings().work_scale,
                        help="fraction of the frame size GrabCut and the flow run at")
    parser.add_argument("--refine-scale", type=float, default=SegmentSettings().refine_scale,
                        help="fraction of the frame size each frame's edge is cut again at, close to it (0: not)")
    parser.add_argument("--refine-band", type=float, default=SegmentSettings().refine_band,
                        help="frame pixels the edge cut may move the edge either side (wider: thin legs back, slower)")
    parser.add_argument("--refine-cut", choices=REFINE_CUTS, default=SegmentSettings().refine_cut,
                        help="how the edge cut decides: GrabCut (default; what the tracker does best on) or a "
                             "filter of the colours (about twice as fast, closer J, tracks worse)")
    parser.add_argument("--seed", type=int, default=SegmentSettings().seed,
                        help="of the colour models' random sampling (the same seed gives the same masks)")


def run(args):
    source = FrameSource(args.frames)
    if not 0 <= args.start < len(source):
        raise InputError(f"--start {args.start} is outside the frames 0..{len(source) - 1}")
    first = source.read(args.start)
    if not args.init_mask.is_file():
        raise InputError(f"--init-mask {args.init_mask}: no such file")
    mask = check_key_mask(read_mask(args.init_mask), first.shape, f"the init mask {args.init_mask}")
    excluded = None
    if args.exclude_mask is not None:
        excluded = {args.start: read_mask(args.exclude_mask, first.shape)}
    settings = SegmentSettings(work_scale=args.work_scale, refine_scale=args.refine_scale,
                               refine_band=args.refine_band, refine_cut=args.refine_cut, seed=args.seed)
    run_ = SegmentRun(source, MaskCache(args.out), {args.start: mask}, args.start, args.end, settings, excluded)
    while run_.step():
        pass
    summary = run_.finish()
    for index, reason in run_.reasons.items():
        print(f"flagged frame {index} ({source.names[index]}): {reason}")
    print(json.dumps(summary))
    return 0
