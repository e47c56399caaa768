"""The tracker's second process (core.second_process): a run on two cores tracks the Husky's
Gallop (evaluated by Blender, silhouettes drawn by the core rasterizer) as a run on one does,
its beam branches and other labellings computed there; a run whose second process cannot start
tracks on one; a failing call names its error; a run whose second process dies goes on alone;
one nobody holds ends; the package loads there under Blender's extension name
(tests/test_packaging.py runs that from the installed zip); and numpy's BLAS runs on one thread
while a run steps (core.blas_threads)."""

import gc
import subprocess
import sys

import numpy as np
import pytest

from contour_mocap.bench.tracker_compare import QUATERNIUS_SUBJECT as SUBJECT
from contour_mocap.bench.tracker_compare import side_clip
from contour_mocap.core import blas_threads, second_process
from contour_mocap.core.rotations import euler_to_matrix
from contour_mocap.core.track_run import TrackRun

from conftest import data_path

FRAMES = 12


@pytest.fixture(scope="module")
def gallop():
    return side_clip(data_path("quaternius_animated_animals", "Husky.glb"), "Gallop", FRAMES + 1, 427, 240)


def run_on(clip, two_cores, kill_after=None):
    model, truth, projections, masks = clip
    run = TrackRun(model, 0, truth[0], range(1, FRAMES + 1), lambda f: masks[f], lambda f: projections[f], SUBJECT,
                   two_cores=two_cores)
    while not run.finished:
        run.step()
        if kill_after is not None and len(run.done) == kill_after:
            run.helper._process.kill()
    return run


def test_a_run_on_two_cores_tracks_as_on_one(gallop):
    one, two = run_on(gallop, False), run_on(gallop, True)
    assert one.helper is None
    assert two.helper is not None
    # the gallop opens beam branches: their frames and the other labellings of every frame but
    # the first (tracked while the process starts) ran there
    assert two.helper.submitted["_track_one"] > 0
    assert two.helper.submitted["other_labellings"] == FRAMES - 1
    for a, b in zip(one.done, two.done):
        # the same functions on the same inputs: equal up to rounding (numpy's vector loops
        # start on other memory alignments there)
        assert np.abs(a.basis - b.basis).max() < 1e-9
        assert a.fit_score == pytest.approx(b.fit_score, abs=1e-9)
    assert one.relabel() == two.relabel()
    assert two.helper is None           # relabel() ended it
    for a, b in zip(one.done, two.done):
        assert np.abs(a.basis - b.basis).max() < 1e-9


def test_a_run_whose_second_process_dies_goes_on_alone(gallop):
    run = run_on(gallop, True, kill_after=3)
    assert len(run.done) == FRAMES and run.helper is None
    reference = run_on(gallop, False)
    for a, b in zip(reference.done, run.done):
        assert np.abs(a.basis - b.basis).max() < 1e-9
    # the other labellings of the frames sent there are lost with it: the run says so, and the
    # poses stay as tracked
    tracked = [t.basis.copy() for t in run.done]
    with pytest.raises(second_process.SecondProcessError, match="stopped"):
        run.relabel()
    assert all(np.array_equal(t.basis, basis) for t, basis in zip(run.done, tracked))


def test_a_second_process_that_cannot_start_leaves_the_run_on_one(gallop, monkeypatch, tmp_path):
    monkeypatch.setattr(second_process, "ROOT", str(tmp_path))     # no package there: its start fails
    run = run_on(gallop, True)
    assert run.helper is None and len(run.done) == FRAMES
    assert run.relabel() == run_on(gallop, False).relabel()


def test_a_failing_call_names_its_error_and_the_process_goes_on():
    process = second_process.SecondProcess()
    try:
        with pytest.raises(second_process.SecondProcessError, match="LinAlgError: Singular matrix"):
            process.submit(np.linalg.inv, np.zeros((3, 3))).value()
        angles = np.array([[0.1, -0.2, 0.3]])
        pending = process.submit(euler_to_matrix, angles, "XYZ")
        assert np.array_equal(pending.value(), euler_to_matrix(angles, "XYZ"))
        assert pending.value() is pending.value()       # asked again, the same reply (not a wait)
    finally:
        process.close()
    with pytest.raises(second_process.SecondProcessError, match="does not take calls"):
        process.submit(euler_to_matrix, angles, "XYZ")


def test_a_second_process_nobody_holds_ends():
    process = second_process.SecondProcess()
    running = process._process
    process.keep([1, 2, 3]).value()
    assert running.poll() is None
    del process
    gc.collect()
    running.wait(timeout=10)        # its input closed: it ends by itself
    assert running.returncode == 0


EXTENSION_NAME = r'''
import importlib.util, sys, types
root = sys.argv[1]
for name in ("bl_ext", "bl_ext.user_default"):       # as Blender makes them
    sys.modules[name] = types.ModuleType(name)
    sys.modules[name].__path__ = []
spec = importlib.util.spec_from_file_location("bl_ext.user_default.contour_mocap", root + "/__init__.py",
                                              submodule_search_locations=[root])
sys.modules[spec.name] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sys.modules[spec.name])
from bl_ext.user_default.contour_mocap.core import rotations, second_process
assert "contour_mocap" not in sys.modules
process = second_process.start().ready()
print(second_process.PACKAGE, process.submit(rotations.euler_to_matrix, [[0.0, 0.0, 1.0]], "XYZ").value().round(3).tolist())
'''


def test_the_second_process_loads_the_package_under_the_extensions_name():
    root = second_process.ROOT
    result = subprocess.run([sys.executable, "-c", EXTENSION_NAME, root], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    name, matrix = result.stdout.split(" ", 1)
    assert name == "bl_ext.user_default.contour_mocap"
    assert matrix.strip() == str(euler_to_matrix(np.array([[0.0, 0.0, 1.0]]), "XYZ").round(3).tolist())


def test_numpy_blas_runs_on_one_thread_within_a_step_and_gets_its_count_back(blas_counts):
    # the pinned numpy wheel brings OpenBLAS: its count is found and set through the library
    two = blas_counts()
    with pytest.raises(ZeroDivisionError):
        with blas_threads.one_blas_thread():
            assert blas_counts() == [1] * len(two)
            1 / 0
    assert blas_counts() == two == [2] * len(two)
