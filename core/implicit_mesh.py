"""Closed meshes from signed distance fields: shape primitives, smooth union, surface nets.

The default dog is modelled as a smooth union of round cones and ellipsoids around its bones
and turned into triangles by naive surface nets: one vertex per grid cell the surface crosses
(the mean of the crossings on the cell's edges), one quad per grid edge with a sign change
joining the four cells around it. Every crossing edge has exactly four cells around it once the
grid has a margin of outside cells, so the result is closed and its quads are wound outwards by
construction, with no lookup tables. Features thinner than a cell are first thickened at a few
samples (`well_composed`) so that no cell holds two pieces of surface, which keeps the result a
manifold. Negative distance is inside.
"""

import numpy as np


# --------------------------------------------------------------------------- primitives

def round_cone(points, a, b, radius_a, radius_b):
    """Signed distance to the hull of two spheres (centres a, b; radii), exact.

    Along the segment the surface is the cone tangent to both spheres, so radii can taper
    smoothly (a leg from thigh to paw, a tail to its tip).
    """
    points = np.asarray(points, np.float64)
    a = np.asarray(a, np.float64)
    axis = np.asarray(b, np.float64) - a
    length = np.sqrt(axis @ axis)
    axis = axis / length
    relative = points - a
    along = relative @ axis
    radial = np.sqrt(np.maximum((relative * relative).sum(-1) - along * along, 0.0))
    sin_slope = (radius_a - radius_b) / length
    cos_slope = np.sqrt(1.0 - sin_slope * sin_slope)
    # position along the tangent line, which touches sphere a at 0 and sphere b at length*cos
    tangent = along * cos_slope - radial * sin_slope
    side = along * sin_slope + radial * cos_slope - radius_a
    to_a = np.sqrt(along * along + radial * radial) - radius_a
    beyond = along - length
    to_b = np.sqrt(beyond * beyond + radial * radial) - radius_b
    return np.where(tangent < 0, to_a, np.where(tangent > length * cos_slope, to_b, side))


def ellipsoid(points, centre, radii):
    """Approximate signed distance to an axis-aligned ellipsoid (exact sign, smooth, near-metric)."""
    scaled = (np.asarray(points, np.float64) - centre) / np.asarray(radii, np.float64)
    k0 = np.sqrt((scaled * scaled).sum(-1))
    scaled2 = scaled / np.asarray(radii, np.float64)
    k1 = np.sqrt((scaled2 * scaled2).sum(-1))
    return np.where(k1 > 0, k0 * (k0 - 1.0) / np.maximum(k1, 1e-300), -float(np.min(radii)))


def smooth_min(a, b, blend):
    """Polynomial smooth minimum: the union of two shapes with a fillet about `blend` wide."""
    if blend <= 0:
        return np.minimum(a, b)
    h = np.maximum(blend - np.abs(a - b), 0.0) / blend
    return np.minimum(a, b) - h * h * blend * 0.25


# --------------------------------------------------------------------------- polygonizing

def grid_axes(lower, upper, cell):
    """Sample coordinates along x, y, z covering [lower, upper] with two outside cells of margin.

    Samples are placed symmetrically about the box's centre (exactly, in floating point), so a
    shape symmetric about a centre plane gives a mirror-symmetric mesh.
    """
    axes = []
    for lo, hi in zip(lower, upper):
        count = int(np.ceil((hi - lo) / cell)) + 5
        middle = 0.5 * (lo + hi)
        axes.append(middle + cell * (np.arange(count) - 0.5 * (count - 1)))
    return axes


# The eight corners of a cell as (dx, dy, dz), and its twelve edges as corner pairs.
_CORNERS = [(dx, dy, dz) for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)]
_CUBE_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8)
               if sum(abs(p - q) for p, q in zip(_CORNERS[a], _CORNERS[b])) == 1]


def _components(member):
    """Connected groups (along cube edges) of the corners flagged in `member` (..., 8) bool."""
    label = np.where(member, np.arange(8), -1)
    for _ in range(3):          # three sweeps settle any group in a cube (its diameter is 3)
        for a, b in _CUBE_EDGES:
            both = member[..., a] & member[..., b]
            low = np.minimum(label[..., a], label[..., b])
            label[..., a] = np.where(both, low, label[..., a])
            label[..., b] = np.where(both, low, label[..., b])
    roots = (label == np.arange(8)) & member
    return roots.sum(-1)


# Each cell face as its four corners (a, b, c, d), ordered so that (a, d) and (b, c) are diagonals.
_FACES = [tuple(k for k, c in enumerate(_CORNERS) if c[axis] == side) for axis in range(3) for side in (0, 1)]


def _critical_cells(inside):
    """Cells whose surface patch would not be one disc: the cell's inside corners, or its outside
    corners, fall apart into two groups, or one of its faces is a checkerboard (its diagonals
    disagree, so the mesh edge across that face would join four triangles)."""
    corners = np.stack([inside[dx:dx + inside.shape[0] - 1, dy:dy + inside.shape[1] - 1,
                               dz:dz + inside.shape[2] - 1] for dx, dy, dz in _CORNERS], axis=-1)
    critical = (_components(corners) > 1) | (_components(~corners) > 1)
    for a, b, c, d in _FACES:
        critical |= (corners[..., a] == corners[..., d]) & (corners[..., b] == corners[..., c]) \
            & (corners[..., a] != corners[..., b])
    return critical


def well_composed(values):
    """`values` with a few outside samples made inside until every cell's patch is one disc.

    Naive surface nets joins everything inside a cell into one vertex; where a feature is
    thinner than a cell, a cell (or a face) can hold two separate pieces of surface and the mesh
    pinches or shares an edge among four triangles. Making the cell's outside sample nearest
    zero (the least certain one) inside joins the pieces: the shape thickens by under a cell
    there, and projecting the vertices onto the surface afterwards hides it. Samples only ever
    go from outside to inside, so the repair ends.
    """
    values = np.array(values, np.float64)
    while True:
        inside = values < 0
        critical = np.argwhere(_critical_cells(inside))
        if not len(critical):
            return values
        for cell in critical:
            corners = [tuple(cell + c) for c in _CORNERS]
            outside = [c for c in corners if values[c] >= 0]
            if outside:            # an earlier flip this round may have fixed the cell already
                target = min(outside, key=lambda c: (values[c], c))
                values[target] = -1e-12 - 1e-9 * values[target]


def surface_nets(values, axes):
    """Vertices (V, 3) and triangles (T, 3) of the zero set of `values` sampled on the grid `axes`.

    The grid's outermost samples must be outside (positive); each triangle is counter-clockwise
    seen from outside.
    """
    values = np.asarray(values, np.float64)
    inside = values < 0
    if inside[0].any() or inside[-1].any() or inside[:, 0].any() or inside[:, -1].any() \
            or inside[:, :, 0].any() or inside[:, :, -1].any():
        raise ValueError("the shape reaches the edge of the sampling grid")
    shape = values.shape
    cells = tuple(n - 1 for n in shape)
    total = np.zeros(cells + (3,))
    count = np.zeros(cells)
    crossings = []
    for axis in range(3):
        low = [slice(None)] * 3
        high = [slice(None)] * 3
        low[axis], high[axis] = slice(0, -1), slice(1, None)
        f0, f1 = values[tuple(low)], values[tuple(high)]
        crossed = inside[tuple(low)] != inside[tuple(high)]
        fraction = np.where(crossed, f0 / np.where(crossed, f0 - f1, 1.0), 0.0)
        point = np.zeros(f0.shape + (3,))
        for k in range(3):
            view = [1, 1, 1]
            view[k] = -1
            if k == axis:
                step = np.diff(axes[k]).reshape(view)
                point[..., k] = axes[k][:-1].reshape(view) + fraction * step
            else:
                point[..., k] = axes[k].reshape(view)
        point[~crossed] = 0.0
        # each crossing edge touches the four cells around it; add it to each
        others = [k for k in range(3) if k != axis]
        for d0 in (0, 1):
            for d1 in (0, 1):
                window = [slice(None)] * 3
                window[others[0]] = slice(d0, d0 + cells[others[0]])
                window[others[1]] = slice(d1, d1 + cells[others[1]])
                total += point[tuple(window)]
                count += crossed[tuple(window)]
        crossings.append(crossed)
    active = count > 0
    index = np.full(cells, -1, np.int64)
    index[active] = np.arange(int(active.sum()))
    vertices = total[active] / count[active][:, None]

    quads = []
    for axis, crossed in enumerate(crossings):
        b, c = (axis + 1) % 3, (axis + 2) % 3
        edges = np.argwhere(crossed)
        # edges on the grid's outer faces have no four cells around them and never cross
        lower_inside = inside[tuple(edges.T)]
        corners = []
        for db, dc in ((-1, -1), (0, -1), (0, 0), (-1, 0)):
            cell = edges.copy()
            cell[:, b] += db
            cell[:, c] += dc
            corners.append(index[tuple(cell.T)])
        quad = np.stack(corners, axis=1)
        quad[~lower_inside] = quad[~lower_inside][:, ::-1]
        quads.append(quad)
    quads = np.concatenate(quads)
    return vertices, _split_quads(vertices, quads)


def _split_quads(vertices, quads):
    """Two triangles per quad, cut along the shorter diagonal; winding is kept."""
    q0, q1, q2, q3 = (vertices[quads[:, k]] for k in range(4))
    d02 = ((q0 - q2) ** 2).sum(-1)
    d13 = ((q1 - q3) ** 2).sum(-1)
    short02 = d02 <= d13
    first = np.where(short02[:, None], quads[:, [0, 1, 2]], quads[:, [0, 1, 3]])
    second = np.where(short02[:, None], quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])
    return np.stack([first, second], axis=1).reshape(-1, 3)


def project_to_surface(points, distance, spacing, steps=3):
    """Move points onto the zero set of `distance` (a callable on (N, 3) arrays) by Newton steps.

    A step never exceeds half of `spacing`, so points stay near the cell that made them.
    """
    points = np.array(points, np.float64)
    h = 0.25 * spacing
    offsets = np.eye(3) * h
    for _ in range(steps):
        value = distance(points)
        gradient = np.stack([(distance(points + offsets[k]) - distance(points - offsets[k])) / (2 * h)
                             for k in range(3)], axis=1)
        norm2 = (gradient * gradient).sum(-1)
        move = -(value / np.maximum(norm2, 1e-12))[:, None] * gradient
        size = np.sqrt((move * move).sum(-1))
        limit = 0.5 * spacing
        move *= np.where(size > limit, limit / np.maximum(size, 1e-300), 1.0)[:, None]
        points += move
    return points


def mesh_from_distance(distance, lower, upper, cell, project_steps=3):
    """A closed, outward-wound triangle mesh of {distance < 0} within the box [lower, upper]."""
    axes = grid_axes(lower, upper, cell)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = well_composed(distance(grid.reshape(-1, 3)).reshape(grid.shape[:3]))
    vertices, triangles = surface_nets(values, axes)
    if project_steps:
        vertices = project_to_surface(vertices, distance, cell, project_steps)
    return vertices, triangles


# --------------------------------------------------------------------------- checks

def closed_surface_problems(triangles, vertex_count):
    """What keeps a triangle mesh from being a closed, consistently wound surface ([] if nothing).

    Closed and consistent means each directed edge occurs once and its reverse occurs once:
    every edge is shared by exactly two triangles that run along it in opposite directions.
    """
    triangles = np.asarray(triangles, np.int64)
    problems = []
    if len(triangles) == 0:
        return ["no triangles"]
    if (triangles[:, 0] == triangles[:, 1]).any() or (triangles[:, 1] == triangles[:, 2]).any() \
            or (triangles[:, 0] == triangles[:, 2]).any():
        problems.append("degenerate triangles (a repeated vertex)")
    heads = triangles.ravel()
    tails = np.roll(triangles, -1, axis=1).ravel()
    directed = heads * vertex_count + tails
    unique, counts = np.unique(directed, return_counts=True)
    if (counts > 1).any():
        problems.append(f"{int((counts > 1).sum())} directed edges used more than once "
                        "(flipped triangles or edges shared by more than two)")
    reverse = tails * vertex_count + heads
    missing = ~np.isin(reverse, unique)
    if missing.any():
        problems.append(f"{int(missing.sum())} edges with one triangle only (holes)")
    used = np.zeros(vertex_count, bool)
    used[heads] = True
    if not used.all():
        problems.append(f"{int((~used).sum())} vertices in no triangle")
    return problems
