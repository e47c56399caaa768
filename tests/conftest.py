"""Shared fixtures. Core tests need no bpy; Blender tests use `blender` (a factory-fresh scene
with the extension registered) and run the real operators."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("CONTOUR_MOCAP_DATA", REPO.parent / "shared" / "data")).resolve()


def data_path(*parts):
    """A file of the third-party test data, read in place (never copied into the repository)."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.fail(f"test data missing: {path} (set CONTOUR_MOCAP_DATA to the shared data folder)")
    return path


def ensure_registered():
    """Register the extension once per test process (whoever needs it first)."""
    import bpy
    import contour_mocap

    if not hasattr(bpy.types, "CONTOUR_MOCAP_OT_import_asf"):
        contour_mocap.register()
    return bpy


@pytest.fixture
def blender():
    """bpy with an empty factory scene and the extension registered once per session."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_registered()
    yield bpy


@pytest.fixture
def blas_counts():
    """numpy's OpenBLAS set to two threads for a test, whatever the environment asked for, and
    put back after; yields a function giving its thread counts now (one per OpenBLAS numpy
    loaded)."""
    from contour_mocap.core import blas_threads

    counts = blas_threads.controls()
    assert counts, "numpy's OpenBLAS was not found beside numpy"
    before = [get_count() for _, get_count in counts]
    for set_count, _ in counts:
        set_count(2)
    try:
        yield lambda: [get_count() for _, get_count in counts]
    finally:
        for (set_count, _), count in zip(counts, before):
            set_count(count)
