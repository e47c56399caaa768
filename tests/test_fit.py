"""The initial fit (core/fit.py) on a rig whose true pose is known: the Husky at a Gallop frame,
its silhouette drawn by the core rasterizer, the rig starting at rest with its joints pinned as
an artist would click them. The refinement stage (the silhouette tracker's all-joints fit after
the pattern search) must bring the model closer than the search alone."""

import numpy as np
import pytest

from contour_mocap.bench.tracker_compare import QUATERNIUS_SUBJECT as SUBJECT
from contour_mocap.bench.tracker_compare import side_clip
from contour_mocap.core.fit import FitSettings, Pin, fit_initial_pose, joints_of, silhouette_of
from contour_mocap.core.pose_state import axis_angle_matrix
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
    # measured: search alone IoU 0.855, pins 2.7 px; refined IoU 0.876, pins 1.5 px (before the search's
    # whole-body moves acted: 0.625 / 9.3 px and 0.752 / 1.6 px)
    assert refined.iou > 0.72 and np.mean(refined.pin_errors) < 4.0


def test_whole_body_moves_turn_the_model_onto_a_tilted_subject(gallop_frame):
    """The Husky galloping uphill: its true pose turned 20 degrees in the Subject Plane (about the
    plane's normal, through the body). Only the search's whole-body rotation can tilt a rig whose
    root is not a bone freedom, so the fitted joints land on the tilted ones only if that move acts."""
    model, truth, P, _ = gallop_frame
    world = forward_kinematics(model.skeleton, truth, root=model.armature_matrix)
    centre = world[:, :3, 3].mean(axis=0)
    turn = np.eye(4)
    turn[:3, :3] = axis_angle_matrix(SUBJECT[:3, 2], np.radians(20.0))
    turn[:3, 3] = centre - turn[:3, :3] @ centre
    tilted = turn @ world
    mask = silhouette_of(model, tilted, P, (180, 320))
    settings = FitSettings(fit_bone_scales=False, refine_iterations=0, try_both_facings=False)
    result = fit_initial_pose(model, mask, P, SUBJECT, start_basis=truth, settings=settings)
    fitted = forward_kinematics(model.skeleton, result.basis, root=model.armature_matrix)
    target_heads, _ = joints_of(model, tilted, P)
    heads, _ = joints_of(model, fitted, P)
    error = np.mean(np.linalg.norm(heads - target_heads, axis=1))
    print(f"tilted subject: IoU {result.iou:.3f}, joints within {error:.1f} px on average")
    # measured: IoU 0.821, 6.0 px; with the whole-body moves inert (as they were) 0.531, 36.3 px
    assert result.iou > 0.78 and error < 10.0
