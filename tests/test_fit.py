"""The initial fit (core/fit.py) on a rig whose true pose is known: the Husky at a Gallop frame,
its silhouette drawn by the core rasterizer, the rig starting at rest with its joints pinned as
an artist would click them. The refinement stage (the silhouette tracker's all-joints fit after
the pattern search) must bring the model closer than the search alone."""

import numpy as np
import pytest

from contour_mocap.bench.tracker_compare import QUATERNIUS_SUBJECT as SUBJECT
from contour_mocap.bench.tracker_compare import side_clip
from contour_mocap.core.fit import FitSettings, Pin, fit_initial_pose, joints_of
from contour_mocap.core.skeleton import forward_kinematics

from conftest import data_path


@pytest.fixture(scope="module")
def gallop_frame():
    model, bases, projections, masks = side_clip(data_path("quaternius_animated_animals", "Husky.glb"), "Gallop",
                                                 3, 320, 180)
    return model, bases[2], projections[2], masks[2]


def _pins(model, basis, P, bones):
    heads, _ = joints_of(model, forward_kinematics(model.skeleton, basis, root=model.armature_matrix), P)
    return [Pin(int(b), "head", *heads[b]) for b in bones]


def test_refinement_beats_the_pattern_search_alone(gallop_frame):
    model, truth, P, mask = gallop_frame
    legs = [b for b in range(len(model.skeleton)) if model.components[b] in (2, 3, 4, 5)]
    pins = _pins(model, truth, P, legs)
    results = {}
    for iterations in (0, FitSettings().refine_iterations):
        settings = FitSettings(refine_iterations=iterations, fit_bone_scales=False)
        results[iterations] = fit_initial_pose(model, mask, P, SUBJECT, pins=pins, settings=settings)
    searched, refined = results[0], results[FitSettings().refine_iterations]
    print(f"search alone: IoU {searched.iou:.3f}, pins {np.mean(searched.pin_errors):.2f} px; "
          f"refined: IoU {refined.iou:.3f}, pins {np.mean(refined.pin_errors):.2f} px")
    assert refined.iou > searched.iou + 0.01 or np.mean(refined.pin_errors) < 0.8 * np.mean(searched.pin_errors)
    # measured: search alone IoU 0.625, pins 9.3 px; refined IoU 0.752, pins 1.6 px
    assert refined.iou > 0.72 and np.mean(refined.pin_errors) < 4.0
