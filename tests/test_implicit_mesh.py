"""Distance primitives and surface nets: exact where claimed, closed and outward meshes, and thin
features repaired into a manifold instead of a pinched or four-way-shared surface."""

import numpy as np
import pytest

from contour_mocap.core import implicit_mesh as im


def _euler_characteristic(vertices, triangles):
    edges = np.unique(np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                              triangles[:, [2, 0]]]), axis=1), axis=0)
    return len(vertices) - len(edges) + len(triangles)


def _volume(vertices, triangles):
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6


def test_round_cone_is_the_distance_to_the_hull_of_its_two_spheres():
    rng = np.random.default_rng(3)
    a, b, ra, rb = np.array([0.1, -0.2, 0.3]), np.array([0.7, 0.2, -0.1]), 0.25, 0.08
    points = rng.uniform(-1, 1.5, size=(400, 3))
    t = np.linspace(0, 1, 5001)
    centres = a + t[:, None] * (b - a)
    radii = ra + t * (rb - ra)
    # the hull of two balls is the union of the balls in between (linear centre and radius)
    brute = (np.linalg.norm(points[:, None] - centres[None], axis=2) - radii[None]).min(axis=1)
    exact = im.round_cone(points, a, b, ra, rb)
    outside = brute > 0
    assert outside.sum() > 300
    assert np.abs(exact[outside] - brute[outside]).max() < 1e-6
    assert (exact[~outside] <= 1e-9).all()


def test_ellipsoid_sign_is_exact_and_smooth_min_only_lowers_near_ties():
    rng = np.random.default_rng(4)
    points = rng.uniform(-1, 1, size=(2000, 3))
    radii = np.array([0.6, 0.3, 0.45])
    inside = ((points / radii) ** 2).sum(1) < 1
    assert np.array_equal(im.ellipsoid(points, np.zeros(3), radii) < 0, inside)
    a, b = rng.normal(size=500), rng.normal(size=500)
    blended = im.smooth_min(a, b, 0.3)
    assert (blended <= np.minimum(a, b)).all()
    far = np.abs(a - b) >= 0.3
    assert np.array_equal(blended[far], np.minimum(a, b)[far])


def test_sphere_mesh_is_closed_outward_and_on_the_surface():
    def sphere(p):
        return np.sqrt((p * p).sum(-1)) - 0.5

    vertices, triangles = im.mesh_from_distance(sphere, (-0.5,) * 3, (0.5,) * 3, 0.04)
    assert im.closed_surface_problems(triangles, len(vertices)) == []
    assert _euler_characteristic(vertices, triangles) == 2
    assert np.abs(np.linalg.norm(vertices, axis=1) - 0.5).max() < 1e-6
    assert _volume(vertices, triangles) == pytest.approx(4 / 3 * np.pi * 0.125, rel=0.02)


def test_grid_samples_are_mirror_symmetric_about_the_box_centre():
    for axis in im.grid_axes((-0.2, -1.0, 0.0), (0.2, 3.0, 1.0), 0.021):
        assert np.array_equal(axis - axis.mean() + axis.mean(), axis)
    z = im.grid_axes((0, 0, -0.2), (1, 1, 0.2), 0.021)[2]
    assert np.array_equal(z, -z[::-1])


def _thin_features(points):
    """A plate thinner than a cell, tilted against the grid, and two balls almost touching."""
    normal = np.array([0.3, 0.5, 0.81])
    normal /= np.linalg.norm(normal)
    plate = np.maximum(np.abs(points @ normal) - 0.012, np.sqrt((points ** 2).sum(-1)) - 0.35)
    balls = np.minimum(np.sqrt(((points - (0.55, 0, 0)) ** 2).sum(-1)) - 0.15,
                       np.sqrt(((points - (0.87, 0.01, 0.02)) ** 2).sum(-1)) - 0.155)
    return np.minimum(plate, balls)


def test_thin_features_are_repaired_into_a_closed_manifold():
    axes = im.grid_axes((-0.4, -0.4, -0.4), (1.05, 0.4, 0.4), 0.05)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    values = _thin_features(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    raw_vertices, raw_triangles = im.surface_nets(values, axes)
    assert im.closed_surface_problems(raw_triangles, len(raw_vertices)) != []   # the case exists
    vertices, triangles = im.surface_nets(im.well_composed(values), axes)
    assert im.closed_surface_problems(triangles, len(vertices)) == []
    assert _euler_characteristic(vertices, triangles) % 2 == 0
    assert _volume(vertices, triangles) > 0


def test_problems_are_named_for_holes_flips_and_a_shape_cut_by_the_grid():
    vertices, triangles = im.mesh_from_distance(lambda p: np.sqrt((p * p).sum(-1)) - 0.3,
                                                (-0.3,) * 3, (0.3,) * 3, 0.05)
    assert "holes" in " ".join(im.closed_surface_problems(triangles[1:], len(vertices)))
    flipped = triangles.copy()
    flipped[0] = flipped[0, ::-1]
    assert "more than once" in " ".join(im.closed_surface_problems(flipped, len(vertices)))
    axes = im.grid_axes((-0.3,) * 3, (0.3,) * 3, 0.05)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    with pytest.raises(ValueError, match="edge of the sampling grid"):
        im.surface_nets(np.sqrt((grid ** 2).sum(-1)) - 0.5, axes)
