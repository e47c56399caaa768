"""`bench`: one benchmark run (dataset, whole pipeline, scores as JSON); bench/run.py does the
work. The benchmark harness lives in the repository, not in the packaged extension."""

from ..core.errors import InputError

NAME = "bench"
HELP = "run the whole pipeline on a benchmark dataset and write its scores as JSON"


def _harness():
    try:
        from ..bench import run
    except ImportError:
        raise InputError("the benchmark harness (bench/) is not installed: run from a repository checkout") from None
    return run


def add_arguments(parser):
    try:
        _harness().add_arguments(parser)
    except InputError:
        parser.add_argument("args", nargs="*")


def run(args):
    return _harness().run(args)
