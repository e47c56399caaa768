"""The model's silhouette in the image (Step 5): projection, rasterization and the outer outline.

Pixels follow the core convention: origin at the top-left corner, x right, y down, pixel (x, y)
covers [x, x+1] x [y, y+1]. A pixel is covered when its centre lies in (or on) a triangle; the
rasterizer accumulates per-row spans with a running sum, so overlapping triangles make a union
(OpenCV's fillPoly would XOR them) and there is no Python loop over triangles.

The outer outline's points are snapped onto the projected silhouette edges (mesh edges between a
front- and a back-facing triangle, or open edges): every point of a mesh's outer outline lies on
one, and only visible geometry reaches the outer outline, so an edge hidden behind the body never
becomes contour. Each contour point keeps its edge and the position along it, so it can be moved
with the skin when the pose changes.
"""

from dataclasses import dataclass

import cv2
import numpy as np


def project(P, points):
    """(N, 3) world points through the (3, 4) matrix P -> (N, 2) pixels and (N,) depth (the
    homogeneous w, which is the camera depth for P = K [R | t])."""
    P = np.asarray(P, np.float64)
    homogeneous = np.asarray(points, np.float64) @ P[:, :3].T + P[:, 3]
    w = homogeneous[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return homogeneous[:, :2] / w[:, None], w


def bounding_box(points, shape, margin=2):
    """(x0, y0, x1, y1) integer box around 2D points, grown by `margin`, clipped to the image."""
    height, width = shape
    if not np.isfinite(points).all():
        points = points[np.isfinite(points).all(axis=1)]
    if not len(points):
        return 0, 0, 0, 0
    # per coordinate, as reductions over (N, 2)'s short rows are slow
    low = np.floor([points[:, 0].min(), points[:, 1].min()]).astype(int) - margin
    high = np.ceil([points[:, 0].max(), points[:, 1].max()]).astype(int) + margin
    return max(low[0], 0), max(low[1], 0), min(high[0], width), min(high[1], height)


def rasterize(triangles_2d, shape, box=None):
    """Union of 2D triangles (F, 3, 2) as a bool mask of `shape` (H, W), or of the sub-image
    `box` (x0, y0, x1, y1) when given (coordinates stay whole-image pixels)."""
    x0, y0, x1, y1 = box if box is not None else (0, 0, shape[1], shape[0])
    width, height = x1 - x0, y1 - y0
    if width <= 0 or height <= 0:
        return np.zeros((max(height, 0), max(width, 0)), bool)
    tri = np.asarray(triangles_2d, np.float64)
    if not np.isfinite(tri).all():
        tri = tri[np.isfinite(tri).all(axis=(1, 2))]
    xs, ys = _by_height(tri)
    xs, ys = xs - x0, ys - y0
    first = np.maximum(np.ceil(ys[0] - 0.5), 0).astype(np.int64)
    last = np.minimum(np.floor(ys[2] - 0.5), height - 1).astype(np.int64)
    rows_per = np.where(ys[2] > ys[0], np.maximum(last - first + 1, 0), 0)
    # one span per triangle and pixel row it covers
    owner = np.repeat(np.arange(len(first)), rows_per)
    rows = np.repeat(first - (np.cumsum(rows_per) - rows_per), rows_per) + np.arange(len(owner))
    y = rows + 0.5
    ax, bx, cx, ay, by, cy = (corner[owner] for corner in (*xs, *ys))
    x_long = _edge_x(ax, ay, cx, cy, y)
    upper = y < by
    x_short = _edge_x(np.where(upper, ax, bx), np.where(upper, ay, by), np.where(upper, bx, cx),
                      np.where(upper, by, cy), y)
    left = np.ceil(np.minimum(x_long, x_short) - 0.5).astype(np.int64)
    right = np.floor(np.maximum(x_long, x_short) - 0.5).astype(np.int64)
    # an empty span (left > right, or outside the box) gets right = left - 1: its +1 and -1
    # fall on one cell and cancel, so it needs no removing
    left = np.minimum(np.maximum(left, 0), width)
    right = np.maximum(np.minimum(right, width - 1), left - 1)
    stride = width + 1
    size = height * stride
    coverage = (np.bincount(rows * stride + left, minlength=size)
                - np.bincount(rows * stride + right + 1, minlength=size))
    return np.cumsum(coverage.reshape(height, stride)[:, :width], axis=1) > 0


def _by_height(tri):
    """The corners of triangles (F, 3, 2) from top to bottom, as (3, F) arrays of x and of y: a
    stable sort of their y (ties keep the corners' order), by each corner's rank."""
    y0, y1, y2 = tri[:, 0, 1], tri[:, 1, 1], tri[:, 2, 1]
    ranks = ((y1 < y0).astype(np.int64) + (y2 < y0), (y0 <= y1).astype(np.int64) + (y2 < y1),
             (y0 <= y2).astype(np.int64) + (y1 <= y2))
    index = np.arange(len(tri))
    xs, ys = np.empty((3, len(tri))), np.empty((3, len(tri)))
    for corner, rank in enumerate(ranks):
        xs[rank, index] = tri[:, corner, 0]
        ys[rank, index] = tri[:, corner, 1]
    return xs, ys


def _edge_x(px, py, qx, qy, y):
    """x where the line through p, q meets height y (p's x for a horizontal edge)."""
    dy = qy - py
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dy != 0, (y - py) / dy, 0.0)
    return px + np.minimum(np.maximum(t, 0.0), 1.0) * (qx - px)


def outer_outline(mask, offset=(0, 0)):
    """(N, 2) int pixels of the outer outline(s) of a bool mask (OpenCV's external contours,
    every boundary pixel), in whole-image coordinates when `mask` is a sub-image at `offset`."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2), np.int64)
    return np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.int64) + np.asarray(offset, np.int64)


def fill_holes(mask):
    """The mask with every background region not connected to the image border filled, so only
    outer outlines remain."""
    mask = np.asarray(mask, bool)
    padded = np.pad(mask, 1).astype(np.uint8)
    flood = padded.copy()
    cv2.floodFill(flood, None, (0, 0), 2)
    return (flood != 2)[1:-1, 1:-1]


@dataclass
class ModelContour:
    """Points of the model's outer outline lying on mesh edges, one row per point."""

    edge: np.ndarray     # (n,) mesh edge index
    t: np.ndarray        # (n,) position along the edge from its first vertex (0..1)
    xy: np.ndarray       # (n, 2) pixels
    mask: np.ndarray     # bool sub-image of the rasterized model
    box: tuple           # (x0, y0, x1, y1) of `mask` in the image


def signed_areas(triangles_2d):
    """(F,) twice the signed area of each 2D triangle: its sign is the triangle's facing."""
    tri = triangles_2d
    return ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
            - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))


def covering_triangles(triangles_2d, closed, areas=None):
    """The projected triangles whose union is the silhouette: for a closed, consistently oriented
    mesh the triangles of one facing (the fewer) already cover it, as a ray through any covered
    pixel enters and leaves the surface, so half the triangles need drawing; otherwise all.
    areas: their signed_areas, when the caller has them."""
    if not closed:
        return triangles_2d
    positive = (signed_areas(triangles_2d) if areas is None else areas) > 0
    chosen = positive if 2 * np.count_nonzero(positive) <= len(positive) else ~positive
    return triangles_2d.compress(chosen, axis=0)


def silhouette_edges(areas, faces, open_edge):
    """(E,) True for edges between a front- and a back-facing triangle (`areas`: the projected
    triangles' signed_areas), and for open edges."""
    facing = np.sign(areas)
    second = np.where(faces[:, 1] >= 0, facing[np.maximum(faces[:, 1], 0)], np.nan)
    return open_edge | (facing[faces[:, 0]] != second)


def model_contour(pixels, depth, triangles, edges, faces, open_edge, shape, *, snap_radius=2, edge_sample=0.5,
                  closed=False):
    """The model's outer outline snapped onto its silhouette edges.

    pixels (V, 2), depth (V,): projected vertices. Outline pixels farther than `snap_radius`
    pixels from every silhouette edge (e.g. where the image border cuts the model) are dropped.
    closed: the mesh is closed and consistently oriented (TrackerModel.closed).
    """
    box = bounding_box(pixels, shape, margin=snap_radius + 2)
    projected = pixels.take(triangles, axis=0)     # ndarray.take: row gathers by fancy index are slow
    areas = signed_areas(projected)
    mask = rasterize(covering_triangles(projected, closed, areas), shape, box)
    outline = outer_outline(mask, box[:2])
    candidates = np.flatnonzero(silhouette_edges(areas, faces, open_edge))
    if not len(outline) or not len(candidates):
        empty = np.zeros(0, np.int64)
        return ModelContour(empty, np.zeros(0), np.zeros((0, 2)), mask, box)
    windows = _snap_windows(outline, box, snap_radius)
    owner = _edge_owner_image(pixels, depth, edges, candidates, box, edge_sample, windows)
    chosen, t = _snap(outline, owner[windows], pixels, edges)
    keep = chosen >= 0
    chosen, t = chosen[keep], t[keep]
    ends = edges.take(chosen, axis=0)
    a, b = pixels.take(ends[:, 0], axis=0), pixels.take(ends[:, 1], axis=0)
    return ModelContour(chosen, t, a + t[:, None] * (b - a), mask, box)


def _snap_windows(outline, box, radius):
    """(n, (2r+1)^2) flat sub-image cells of the window around each outline pixel (clipped to
    the box): where a snap looks for silhouette edges."""
    x0, y0, x1, y1 = box
    side = 2 * radius + 1
    offsets = np.arange(side * side)
    dx, dy = offsets % side - radius, offsets // side - radius      # row by row, as np.meshgrid's
    gx = np.minimum(np.maximum(outline[:, 0, None] - x0 + dx, 0), x1 - x0 - 1)
    gy = np.minimum(np.maximum(outline[:, 1, None] - y0 + dy, 0), y1 - y0 - 1)
    return gy * (x1 - x0) + gx


def _edge_owner_image(pixels, depth, edges, candidates, box, spacing, cells):
    """A flat sub-image holding, at the given `cells`, the silhouette edge passing through each
    nearest the camera (-1 where none passes, and at every other cell: nothing reads them)."""
    x0, y0, x1, y1 = box
    width, height = x1 - x0, y1 - y0
    read = np.zeros(height * width, bool)
    read[cells] = True
    ends = edges.take(candidates, axis=0)
    a, b = pixels.take(ends[:, 0], axis=0), pixels.take(ends[:, 1], axis=0)
    ab = b - a
    length = np.sqrt(ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1])
    if not np.isfinite(length).all():       # rare: np.nan_to_num only then (it costs more than the rest)
        length = np.nan_to_num(length)
    samples = np.floor(length / spacing).astype(np.int64) + 2
    edge_of = np.repeat(np.arange(len(candidates)), samples)
    starts = np.repeat(np.cumsum(samples) - samples, samples)
    t = (np.arange(len(edge_of)) - starts) / (samples[edge_of] - 1)
    start, step = a.take(edge_of, axis=0), ab.take(edge_of, axis=0)
    ix = np.floor(start[:, 0] + t * step[:, 0]).astype(np.int64) - x0
    iy = np.floor(start[:, 1] + t * step[:, 1]).astype(np.int64) - y0
    inside = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
    inside[inside] = read[iy[inside] * width + ix[inside]]
    cell, edge_of, t = iy[inside] * width + ix[inside], edge_of[inside], t[inside]
    z = depth[ends[:, 0]][edge_of] * (1 - t) + depth[ends[:, 1]][edge_of] * t
    finite = np.isfinite(z)
    cell, edge_of, z = cell[finite], edge_of[finite], z[finite]
    order = np.lexsort((z, cell))  # by cell, nearest first
    cell, edge_of = cell[order], edge_of[order]
    first = np.concatenate(([True], cell[1:] != cell[:-1]))
    owner = np.full(height * width, -1, np.int64)
    owner[cell[first]] = candidates[edge_of[first]]
    return owner


def _snap(outline, edge, pixels, edges):
    """For each outline pixel, the nearest of the edges `edge` (n, w) owning its window's cells
    (-1: none) and the foot on it; (-1, any) where the window holds none."""
    centre = outline + 0.5
    owned = edge >= 0
    ends = edges.take(edge[owned], axis=0)
    a, b = pixels.take(ends[:, 0], axis=0), pixels.take(ends[:, 1], axis=0)
    ab = b - a
    centres = centre.take(np.nonzero(owned)[0], axis=0)
    length2 = ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1]
    to_centre = centres - a
    with np.errstate(divide="ignore", invalid="ignore"):
        along = np.clip(np.where(length2 > 0, (to_centre[:, 0] * ab[:, 0] + to_centre[:, 1] * ab[:, 1]) / length2, 0.0),
                        0.0, 1.0)
    off = a + along[:, None] * ab - centres
    distance = np.full(edge.shape, np.inf)
    distance[owned] = _finite_or_inf(np.sqrt(off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1]))
    t = np.zeros(edge.shape)
    t[owned] = along
    best = np.argmin(distance, axis=1)
    rows = np.arange(len(outline))
    found = np.isfinite(distance[rows, best])
    return np.where(found, edge[rows, best], -1), t[rows, best]


def _finite_or_inf(values):
    """np.nan_to_num(values, nan=np.inf), its cost paid only when a value is not finite."""
    return values if np.isfinite(values).all() else np.nan_to_num(values, nan=np.inf)
