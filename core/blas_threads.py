"""numpy's BLAS held to one thread while a tracker runs, then given back its own count.

numpy's pip wheels bring OpenBLAS, which spreads a matrix product over every core. The
tracker's products are small and many (a few thousand outline points by a few dozen
freedoms), so splitting them costs more than it gains, and OpenBLAS's threads spin on the
other core between calls, where the tracker's second process (core.second_process) works: on
the Husky Gallop a run without OPENBLAS_NUM_THREADS set took 1.8 times as long as with it at 1,
at twice the CPU time. The count cannot be set from the environment once numpy is loaded (as
it is inside Blender), so it is set through the loaded library's own call; a numpy without
OpenBLAS (no such library beside it) is left as it is.
"""

import ctypes
import glob
import os
from contextlib import contextmanager

import numpy as np

# the setter and getter as OpenBLAS builds name them: plain, numpy 1.x's 64-bit-integer build,
# numpy 2's scipy-openblas
_NAMES = (("openblas_set_num_threads", "openblas_get_num_threads"),
          ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
          ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
          ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"))
_controls = None


def _libraries():
    """numpy's own OpenBLAS: in the folder its wheel vendors libraries to (numpy.libs beside the
    package on Linux and Windows, .dylibs inside it on macOS)."""
    package = os.path.dirname(np.__file__)
    folders = (os.path.join(os.path.dirname(package), "numpy.libs"), os.path.join(package, ".libs"),
               os.path.join(package, ".dylibs"))
    return sorted(path for folder in folders for path in glob.glob(os.path.join(folder, "*openblas*")))


def controls():
    """(set, get) of each OpenBLAS numpy loaded (found once)."""
    global _controls
    if _controls is None:
        found = []
        for path in _libraries():
            try:
                library = ctypes.CDLL(path)        # already loaded by numpy: the same library
            except OSError:
                continue
            for setter, getter in _NAMES:
                if hasattr(library, setter) and hasattr(library, getter):
                    set_count, get_count = getattr(library, setter), getattr(library, getter)
                    set_count.argtypes, set_count.restype = [ctypes.c_int], None
                    get_count.argtypes, get_count.restype = [], ctypes.c_int
                    found.append((set_count, get_count))
                    break
        _controls = found
    return _controls


@contextmanager
def one_blas_thread():
    """Within: numpy's BLAS on one thread; after: the count it had."""
    held = [(set_count, get_count()) for set_count, get_count in controls()]
    for set_count, _ in held:
        set_count(1)
    try:
        yield
    finally:
        for set_count, count in held:
            set_count(count)
