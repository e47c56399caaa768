"""The subject frame of step 2: origin, x = direction of travel, y = up, z = normal of the motion
plane. The ground is its x-z plane, the animal moves in its x-y plane; the tracker rotates only
about z and translates only along x and y, and these helpers turn such motions into world ones."""

from dataclasses import dataclass

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class SubjectFrame:
    """origin (3,) and axes (3, 3) whose columns are the unit x, y, z axes in world coordinates."""

    origin: np.ndarray
    axes: np.ndarray

    @classmethod
    def from_matrix(cls, matrix):
        """From a 4x4 object-to-world matrix (e.g. the Subject Plane empty): scale is dropped and
        the axes re-orthonormalised, keeping x and the x-y plane."""
        m = np.asarray(matrix, dtype=float)
        x, y = m[:3, 0], m[:3, 1]
        return cls.from_axes(m[:3, 3], x, y)

    @classmethod
    def from_axes(cls, origin, x, up):
        """Right-handed frame with x along `x` and y the part of `up` orthogonal to it."""
        x = np.asarray(x, dtype=float)
        up = np.asarray(up, dtype=float)
        nx = np.linalg.norm(x)
        if nx == 0:
            raise InputError("subject frame: the direction of travel has zero length")
        x = x / nx
        y = up - (up @ x) * x
        ny = np.linalg.norm(y)
        if ny < 1e-9 * max(1.0, np.linalg.norm(up)):
            raise InputError("subject frame: the up direction is parallel to the direction of travel")
        y = y / ny
        return cls(np.asarray(origin, dtype=float).copy(), np.column_stack((x, y, np.cross(x, y))))

    @property
    def matrix(self):
        """4x4 subject-to-world."""
        m = np.eye(4)
        m[:3, :3] = self.axes
        m[:3, 3] = self.origin
        return m

    def to_world(self, points):
        return np.asarray(points, dtype=float).reshape(-1, 3) @ self.axes.T + self.origin

    def to_local(self, points):
        return (np.asarray(points, dtype=float).reshape(-1, 3) - self.origin) @ self.axes

    def in_plane_motion(self, angle, tx, ty):
        """4x4 world transform of an in-plane motion: rotate by `angle` (radians) about the
        frame's z axis through its origin, then translate by tx along x and ty along y."""
        c, s = np.cos(angle), np.sin(angle)
        local = np.array([[c, -s, 0.0, tx], [s, c, 0.0, ty], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        return self.matrix @ local @ np.linalg.inv(self.matrix)


def ground_from_points(points, toward, travel):
    """The subject frame whose x-z plane passes through three ground points.

    origin = their centroid, y = the plane normal on the side of `toward` (e.g. the camera),
    x = `travel` projected onto the plane (the first-to-second point direction if `travel` is
    normal to it).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) != 3:
        raise InputError(f"the ground needs exactly three points, got {len(p)}")
    normal = np.cross(p[1] - p[0], p[2] - p[0])
    size = np.linalg.norm(normal)
    scale = max(np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[2] - p[0]), 1e-12)
    if size < 1e-6 * scale * scale:
        raise InputError("the three ground points lie on one line")
    centre = p.mean(axis=0)
    normal = normal / size
    if (np.asarray(toward, dtype=float) - centre) @ normal < 0:
        normal = -normal
    x = np.asarray(travel, dtype=float) - (np.asarray(travel, dtype=float) @ normal) * normal
    if np.linalg.norm(x) < 1e-9:
        x = p[1] - p[0]
    return SubjectFrame.from_axes(centre, x, normal)
