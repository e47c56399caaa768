"""The camera model: intrinsics, lens distortion, per-frame pose, projection and back-projection.

Conventions (docs/camera.md has the full list):
- World: Blender's, metres, +Z up.
- A camera pose is given as Blender's camera-to-world matrix (4x4): the camera looks down its
  local -Z with +Y up and +X right. Internally points go to the computer-vision camera frame
  (looks down +Z, +Y down) by `BLENDER_TO_CV = diag(1, -1, -1)`.
- Pixels: origin at the top-left corner of the image, x right, y down; the top-left pixel covers
  [0, 1] x [0, 1], so its centre is (0.5, 0.5). Blender's clip coordinates (0..1 from the
  bottom-left corner) convert by `pixels_from_clip` / `clip_from_pixels`.
- `Intrinsics.focal` is in pixels along x; along y it is `focal * pixel_aspect` (Blender's pixel
  aspect is a pixel's width over its height, so wide pixels give more pixels per radian in y).
- Distortion follows Blender's tracker (libmv): the model maps undistorted normalized coordinates
  (y up, as libmv sees Blender's bottom-left pixels) to distorted ones. `Intrinsics.to_pixels`
  applies it, `Intrinsics.to_normalized` undoes it; the model without a closed form in one
  direction is inverted by Newton iterations.
"""

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

BLENDER_TO_CV = np.diag([1.0, -1.0, -1.0])
DISTORTION_MODELS = ("POLYNOMIAL", "DIVISION", "NUKE", "BROWN")


@dataclass(frozen=True)
class Distortion:
    """A Blender lens distortion model and its coefficients (unused ones stay 0)."""

    model: str = "POLYNOMIAL"
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def __post_init__(self):
        if self.model not in DISTORTION_MODELS:
            raise InputError(f"unknown distortion model {self.model!r}, expected one of {DISTORTION_MODELS}")

    @property
    def is_identity(self):
        return not any((self.k1, self.k2, self.k3, self.k4, self.p1, self.p2))


NO_DISTORTION = Distortion()


@dataclass(frozen=True)
class Intrinsics:
    """Image size and lens of one frame, in pixels with the origin at the top-left corner."""

    width: int
    height: int
    focal: float
    cx: float
    cy: float
    pixel_aspect: float = 1.0
    distortion: Distortion = field(default=NO_DISTORTION)

    @property
    def fy(self):
        return self.focal * self.pixel_aspect

    @property
    def K(self):
        return np.array([[self.focal, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_pixels(self, normalized):
        """(N, 2) undistorted normalized coordinates (x right, y down) -> (N, 2) pixels, distorted."""
        xy = np.asarray(normalized, dtype=float).reshape(-1, 2)
        if not self.distortion.is_identity:
            xy = _distort(self, xy)
        return np.column_stack((xy[:, 0] * self.focal + self.cx, xy[:, 1] * self.fy + self.cy))

    def to_normalized(self, pixels):
        """(N, 2) pixels as seen in the footage -> (N, 2) undistorted normalized coordinates."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        xy = np.column_stack(((uv[:, 0] - self.cx) / self.focal, (uv[:, 1] - self.cy) / self.fy))
        if not self.distortion.is_identity:
            xy = _undistort(self, xy)
        return xy


def pixels_from_clip(clip_xy, width, height):
    """Blender clip coordinates (0..1, origin bottom-left) -> pixels (origin top-left, y down)."""
    c = np.asarray(clip_xy, dtype=float).reshape(-1, 2)
    return np.column_stack((c[:, 0] * width, (1.0 - c[:, 1]) * height))


def clip_from_pixels(pixels, width, height):
    """Pixels (origin top-left, y down) -> Blender clip coordinates (0..1, origin bottom-left)."""
    uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
    return np.column_stack((uv[:, 0] / width, 1.0 - uv[:, 1] / height))


# --- Blender's camera data <-> intrinsics -------------------------------------------------------

def _sensor_fit(sensor_fit, width, height, pixel_aspect_x, pixel_aspect_y):
    """Blender's resolved fit: AUTO picks the longer side of the frame as displayed."""
    if sensor_fit == "AUTO":
        return "HORIZONTAL" if pixel_aspect_x * width >= pixel_aspect_y * height else "VERTICAL"
    return sensor_fit


def _view_factor(fit, width, height, pixel_aspect_x, pixel_aspect_y):
    """Pixels spanned by the sensor side in use (Blender's `viewfac`)."""
    return width if fit == "HORIZONTAL" else height * pixel_aspect_y / pixel_aspect_x


def intrinsics_from_blender(*, lens, sensor_width, sensor_height, sensor_fit, shift_x, shift_y,
                            width, height, pixel_aspect_x=1.0, pixel_aspect_y=1.0,
                            distortion=NO_DISTORTION):
    """Intrinsics of a Blender perspective camera rendered at width x height pixels.

    Mirrors Blender's view-plane computation (sensor fit, lens shift in units of the fitted side,
    pixel aspect) so that projecting with them matches `world_to_camera_view`.
    """
    fit = _sensor_fit(sensor_fit, width, height, pixel_aspect_x, pixel_aspect_y)
    sensor = sensor_height if sensor_fit == "VERTICAL" else sensor_width  # AUTO: always the width
    viewfac = _view_factor(fit, width, height, pixel_aspect_x, pixel_aspect_y)
    ycor = pixel_aspect_y / pixel_aspect_x
    focal = lens * viewfac / sensor
    cx = 0.5 * width - shift_x * viewfac
    cy = 0.5 * height + shift_y * viewfac / ycor
    return Intrinsics(int(width), int(height), float(focal), float(cx), float(cy),
                      float(pixel_aspect_x / pixel_aspect_y), distortion)


def blender_lens_and_shift(intrinsics, *, sensor_width, sensor_height=24.0, sensor_fit="HORIZONTAL"):
    """The inverse of `intrinsics_from_blender`: (lens mm, shift_x, shift_y) for a Blender camera
    with the given sensor and fit, rendered at the intrinsics' size with pixel aspect (pa, 1)."""
    w, h, pa = intrinsics.width, intrinsics.height, intrinsics.pixel_aspect
    fit = _sensor_fit(sensor_fit, w, h, pa, 1.0)
    sensor = sensor_height if sensor_fit == "VERTICAL" else sensor_width
    viewfac = _view_factor(fit, w, h, pa, 1.0)
    lens = intrinsics.focal * sensor / viewfac
    shift_x = (0.5 * w - intrinsics.cx) / viewfac
    shift_y = (intrinsics.cy - 0.5 * h) / (pa * viewfac)
    return float(lens), float(shift_x), float(shift_y)


def intrinsics_from_tracking(*, focal_pixels, principal_point_pixels, pixel_aspect, width, height,
                             distortion=NO_DISTORTION):
    """Intrinsics of a Blender tracking camera (its principal point is from the bottom-left)."""
    ppx, ppy = principal_point_pixels
    return Intrinsics(int(width), int(height), float(focal_pixels), float(ppx), float(height - ppy),
                      float(pixel_aspect), distortion)


# --- One frame's camera -------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameCamera:
    """Intrinsics plus pose of one frame. `camera_to_world` is Blender's camera matrix_world."""

    intrinsics: Intrinsics
    camera_to_world: np.ndarray

    @property
    def world_to_camera(self):
        """(3, 4) [R | t] taking world points to the computer-vision camera frame (+Z forward)."""
        m = np.asarray(self.camera_to_world, dtype=float)
        rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)  # drop scale, as Blender's view does
        r_cv = BLENDER_TO_CV @ rot.T
        return np.column_stack((r_cv, -r_cv @ m[:3, 3]))

    @property
    def centre(self):
        return np.asarray(self.camera_to_world, dtype=float)[:3, 3].copy()

    @property
    def projection(self):
        """P_f: the (3, 4) matrix taking homogeneous world points to homogeneous pixels.
        Linear only: with lens distortion, `project` is the exact image position."""
        return self.intrinsics.K @ self.world_to_camera

    def to_camera(self, points):
        """(N, 3) world points -> (N, 3) computer-vision camera coordinates (z = depth)."""
        rt = self.world_to_camera
        return np.asarray(points, dtype=float).reshape(-1, 3) @ rt[:, :3].T + rt[:, 3]

    def project(self, points):
        """(N, 3) world points -> (N, 2) pixels (distortion applied). Points behind the camera
        come out mirrored; check `depth(points) > 0` where that matters."""
        cam = self.to_camera(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = cam[:, :2] / cam[:, 2:3]
        return self.intrinsics.to_pixels(xy)

    def depth(self, points):
        """(N,) distance of points in front of the camera along its viewing axis."""
        return self.to_camera(points)[:, 2]

    def rays(self, pixels):
        """(N, 2) pixels -> (N, 3) unit world directions of their viewing rays (from `centre`)."""
        xy = self.intrinsics.to_normalized(pixels)
        cam = np.column_stack((xy, np.ones(len(xy))))
        world = cam @ self.world_to_camera[:, :3]  # R^T applied row-wise
        return world / np.linalg.norm(world, axis=1, keepdims=True)

    def back_project(self, pixels, depth):
        """(N, 2) pixels and depth (scalar or (N,)) along the viewing axis -> (N, 3) world points."""
        xy = self.intrinsics.to_normalized(pixels)
        d = np.broadcast_to(np.asarray(depth, dtype=float), (len(xy),))
        cam = np.column_stack((xy * d[:, None], d))
        rt = self.world_to_camera
        return (cam - rt[:, 3]) @ rt[:, :3]

    def intersect_plane(self, pixels, plane_point, plane_normal):
        """(N, 2) pixels -> (N, 3) world points where their rays meet a plane (NaN if parallel
        or behind the camera)."""
        d = self.rays(pixels)
        n = np.asarray(plane_normal, dtype=float)
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((np.asarray(plane_point, dtype=float) - self.centre) @ n) / denom
        s = np.where(np.isfinite(s) & (s > 0), s, np.nan)
        return self.centre + d * s[:, None]


def reprojection_errors(camera, points, pixels):
    """(N,) pixel distance between observed pixels and the projection of their 3D points."""
    return np.linalg.norm(camera.project(points) - np.asarray(pixels, dtype=float).reshape(-1, 2), axis=1)


# --- Distortion (libmv's models, in y-up normalized coordinates) ----------------------------------

def _apply_model(intr, x, y):
    """Undistorted -> distorted, both normalized with y up. Nuke is handled by inversion."""
    d = intr.distortion
    r2 = x * x + y * y
    if d.model == "POLYNOMIAL":
        radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3))
        return (x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x),
                y * radial + 2.0 * d.p2 * x * y + d.p1 * (r2 + 2.0 * y * y))
    if d.model == "DIVISION":
        radial = 1.0 + r2 * (d.k1 + r2 * d.k2)
        return x / radial, y / radial
    if d.model == "BROWN":
        radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * (d.k3 + r2 * d.k4)))
        return (x * radial + d.p1 * (r2 + 2.0 * x * x) + 2.0 * d.p2 * x * y,
                y * radial + d.p2 * (r2 + 2.0 * y * y) + 2.0 * d.p1 * x * y)
    raise AssertionError(d.model)


def _nuke_scale(intr):
    """Nuke normalizes by half the longer side of the (square-pixel) image, not by the focal."""
    half = 0.5 * max(intr.width, intr.height / intr.pixel_aspect)
    return half / intr.focal


def _nuke_undistort(intr, xd, yd):
    """Nuke's model is written as the undistortion of distorted coordinates."""
    d = intr.distortion
    s = _nuke_scale(intr)
    xn, yn = xd / s, yd / s
    x2, y2 = xn * xn, yn * yn
    r2 = x2 + y2
    base = 1.0 + r2 * (d.k1 + r2 * d.k2)
    return xn / (base + d.p1 * y2) * s, yn / (base + d.p2 * x2) * s


def _newton_invert(forward, target_x, target_y, iterations=20):
    """Solve forward(x, y) = target for every point, starting at the target (small distortion)."""
    x, y = target_x.copy(), target_y.copy()
    h = 1e-7
    for _ in range(iterations):
        fx, fy = forward(x, y)
        ex, ey = fx - target_x, fy - target_y
        if np.all(np.abs(ex) + np.abs(ey) < 1e-13):
            break
        ax, ay = forward(x + h, y)
        bx, by = forward(x, y + h)
        j11, j21 = (ax - fx) / h, (ay - fy) / h
        j12, j22 = (bx - fx) / h, (by - fy) / h
        det = j11 * j22 - j12 * j21
        x = x - (j22 * ex - j12 * ey) / det
        y = y - (-j21 * ex + j11 * ey) / det
    return x, y


def _distort(intr, xy):
    x, y_up = xy[:, 0], -xy[:, 1]
    if intr.distortion.model == "NUKE":
        xd, yd = _newton_invert(lambda a, b: _nuke_undistort(intr, a, b), x, y_up)
    else:
        xd, yd = _apply_model(intr, x, y_up)
    return np.column_stack((xd, -yd))


def _undistort(intr, xy):
    x, y_up = xy[:, 0], -xy[:, 1]
    if intr.distortion.model == "NUKE":
        xu, yu = _nuke_undistort(intr, x, y_up)
    else:
        xu, yu = _newton_invert(lambda a, b: _apply_model(intr, a, b), x, y_up)
    return np.column_stack((xu, -yu))
