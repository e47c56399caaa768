"""The reference model's skeleton: rest frames, hierarchy, constraints, and forward kinematics.

Bone frames follow Blender so that Blender can be the oracle: `rest[i]` is the bone's
armature-space rest matrix (origin at the head, +Y towards the tail), and a pose is the per-bone
`basis` matrix Blender calls `matrix_basis`. Forward kinematics is Blender's default evaluation:

    world[i] = world[parent] @ inv(rest[parent]) @ rest[i] @ basis[i]

Per-bone scale is a uniform scale in `basis`; children inherit it, as in Blender.
"""

from dataclasses import dataclass, field

import re

import numpy as np

from .errors import InputError


@dataclass
class Skeleton:
    names: list
    parents: np.ndarray            # (J,) int, -1 for a root
    rest: np.ndarray               # (J, 4, 4) armature-space rest matrices
    lengths: np.ndarray            # (J,) metres
    locked: np.ndarray = None      # (J,) bool: the bone never rotates (the paper's pelvis, sacrum)
    mirror: np.ndarray = None      # (J,) int: the symmetric partner, -1 if none
    free_axes: np.ndarray = None   # (J, 3) bool: rotation about local X, Y, Z allowed
    limits: np.ndarray = None      # (J, 3, 2) radians: local Euler limits per axis (+-inf = free)
    euler_orders: list = None      # per bone, Blender rotation order of `limits`, e.g. 'XYZ'
    deform: np.ndarray = None      # (J,) bool: the bone moves skin (IK/pole helpers do not)
    _levels: list = field(default=None, repr=False, compare=False)
    _relative: tuple = field(default=None, repr=False, compare=False)   # (rest it was taken from, relative_rest)
    _plan: tuple = field(default=None, repr=False, compare=False)       # (parents it was taken from, kinematic_plan)

    def __post_init__(self):
        count = len(self.names)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.rest = np.asarray(self.rest, dtype=np.float64)
        self.lengths = np.asarray(self.lengths, dtype=np.float64)
        if self.parents.shape != (count,) or self.rest.shape != (count, 4, 4) or self.lengths.shape != (count,):
            raise InputError("skeleton arrays disagree on the number of bones")
        if len(set(self.names)) != count:
            raise InputError("skeleton has duplicate bone names")
        defaults = {
            "locked": np.zeros(count, bool),
            "mirror": detect_mirrors(self.names),
            "free_axes": np.ones((count, 3), bool),
            "limits": np.tile(np.array([-np.inf, np.inf]), (count, 3, 1)),
            "deform": np.ones(count, bool),
        }
        for name, value in defaults.items():
            setattr(self, name, value if getattr(self, name) is None else np.asarray(getattr(self, name)))
        if self.euler_orders is None:
            self.euler_orders = ["XYZ"] * count
        self._levels = _hierarchy_levels(self.parents)

    def __len__(self):
        return len(self.names)

    def index(self, name):
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"the skeleton has no bone named {name!r}") from None

    @property
    def levels(self):
        """Bone indices grouped by depth, root-most first: each group depends only on earlier ones."""
        return self._levels

    def children(self, bone):
        return np.flatnonzero(self.parents == bone)

    def depth(self):
        depth = np.zeros(len(self), np.int64)
        for level, bones in enumerate(self._levels):
            depth[bones] = level
        return depth

    def relative_rest(self):
        """inv(rest[parent]) @ rest[i]: each bone's rest frame in its parent's frame (read-only;
        taken once per `rest` array, as every forward kinematics needs it)."""
        if self._relative is None or self._relative[0] is not self.rest:
            relative = self.rest.copy()
            has_parent = self.parents >= 0
            parents_rest = self.rest[self.parents[has_parent]]
            relative[has_parent] = np.linalg.inv(parents_rest) @ self.rest[has_parent]
            relative.setflags(write=False)
            self._relative = (self.rest, relative)
        return self._relative[1]

    def kinematic_plan(self):
        """Per hierarchy level, root-most first: (its root bones, its other bones, their parents),
        taken once per `parents` array (forward kinematics walks them on every call)."""
        if self._plan is None or self._plan[0] is not self.parents:
            plan = []
            for bones in self._levels:
                parents = self.parents[bones]
                plan.append((bones[parents < 0], bones[parents >= 0], parents[parents >= 0]))
            self._plan = (self.parents, plan)
        return self._plan[1]


def _hierarchy_levels(parents):
    count = len(parents)
    depth = np.full(count, -1, np.int64)
    for bone in range(count):
        chain, node, steps = [], bone, 0
        while node >= 0 and depth[node] < 0:
            chain.append(node)
            node = parents[node]
            steps += 1
            if steps > count:
                raise InputError("the bone hierarchy has a cycle")
        base = -1 if node < 0 else depth[node]
        for offset, member in enumerate(reversed(chain)):
            depth[member] = base + 1 + offset
    return [np.flatnonzero(depth == level) for level in range(depth.max() + 1)] if count else []


def rest_basis(count):
    return np.tile(np.eye(4), (count, 1, 1))


def compose_basis(rotations=None, translations=None, scales=None, count=None):
    """Per-bone basis matrices T @ R @ S (Blender's order) from parts; missing parts are identity."""
    count = count if count is not None else len(next(p for p in (rotations, translations, scales) if p is not None))
    basis = rest_basis(count)
    rotation = np.eye(3) if rotations is None else np.asarray(rotations, np.float64)
    scale = np.ones(count) if scales is None else np.asarray(scales, np.float64)
    scale3 = scale[:, None] if scale.ndim == 1 else scale
    basis[:, :3, :3] = rotation * scale3[:, None, :]
    if translations is not None:
        basis[:, :3, 3] = translations
    return basis


def forward_kinematics(skeleton, basis, root=None):
    """World (armature-space) bone matrices for pose `basis` (J,4,4), or (F,J,4,4) for F poses.

    `root` is an optional (4,4) or (F,4,4) transform applied above the root bones (the armature
    object's placement, or the subject frame).
    """
    basis = np.asarray(basis, np.float64)
    batched = basis.ndim == 4
    poses = basis if batched else basis[None]
    relative = skeleton.relative_rest()
    local = relative[None] @ poses
    world = np.empty_like(local)
    top = np.eye(4) if root is None else np.asarray(root, np.float64)
    top = top if top.ndim == 3 else top[None]
    for roots, inner, parents in skeleton.kinematic_plan():
        # ndarray.take: fancy indexing along an axis costs several times more
        if len(roots):
            world[:, roots] = top[:, None] @ local.take(roots, axis=1)
        if len(inner):
            world[:, inner] = world.take(parents, axis=1) @ local.take(inner, axis=1)
    return world if batched else world[0]


def joint_positions(skeleton, world):
    """Heads and tails of every bone from world matrices (..., J, 4, 4): each (..., J, 3)."""
    heads = world[..., :3, 3]
    tails = heads + world[..., :3, 1] * skeleton.lengths[:, None]
    return heads, tails


_MIRROR_RULES = (
    (r"^l(?=[a-z])", "r"), (r"^r(?=[a-z])", "l"),
    (r"\.L$", ".R"), (r"\.R$", ".L"), (r"\.l$", ".r"), (r"\.r$", ".l"),
    (r"_L$", "_R"), (r"_R$", "_L"), (r"_l$", "_r"), (r"_r$", "_l"),
    (r"^L_", "R_"), (r"^R_", "L_"), (r"^l_", "r_"), (r"^r_", "l_"),
    (r"Left", "Right"), (r"Right", "Left"), (r"left", "right"), (r"right", "left"),
    (r"LEFT", "RIGHT"), (r"RIGHT", "LEFT"),
)


_SERIAL_SUFFIX = re.compile(r"_\d+$")


def mirror_name(name, names):
    """The name of `name`'s symmetric partner among `names`, or None.

    Understands CMU prefixes (lfemur/rfemur), Blender suffixes (.L/.R, _l/_r), L_/R_ prefixes and
    Left/Right anywhere in the name.
    """
    for pattern, replacement in _MIRROR_RULES:
        candidate, hits = re.subn(pattern, replacement, name, count=1)
        if hits and candidate != name and candidate in names:
            return candidate
    return None


def detect_mirrors(names):
    """(J,) index of each bone's symmetric partner (-1 when it has none), from the names alone.

    Exporters often append a serial number to every bone (the Fox's b_LeftLeg01_015 and
    b_RightLeg01_019), so when the full names do not pair, names without it are tried.
    """
    lookup = {name: i for i, name in enumerate(names)}
    stems = {}
    for i, name in enumerate(names):
        stems.setdefault(_SERIAL_SUFFIX.sub("", name), []).append(i)
    unique_stems = {stem: found[0] for stem, found in stems.items() if len(found) == 1}
    mirror = np.full(len(names), -1, np.int64)
    for i, name in enumerate(names):
        partner = mirror_name(name, lookup)
        if partner is not None:
            mirror[i] = lookup[partner]
            continue
        stem = _SERIAL_SUFFIX.sub("", name)
        if stem in unique_stems:
            partner = mirror_name(stem, unique_stems)
            if partner is not None:
                mirror[i] = unique_stems[partner]
    # keep only mutual pairs, so an edit to one bone has exactly one partner to follow
    for i, j in enumerate(mirror):
        if j >= 0 and (j == i or mirror[j] != i):
            mirror[i] = -1
    return mirror


def symmetric_pairs(skeleton):
    return [(i, int(j)) for i, j in enumerate(skeleton.mirror) if j > i]


def set_bone_scale(skeleton, scales, bone, value):
    """A copy of per-bone `scales` with `bone` and its symmetric partner both set to `value`."""
    scales = np.array(scales, np.float64)
    scales[bone] = value
    partner = skeleton.mirror[bone]
    if partner >= 0:
        scales[partner] = value
    return scales


def locked_by_name(names, pattern=r"pelvis|sacrum"):
    """Bones the paper keeps from rotating (pelvis, sacrum), found by name."""
    rule = re.compile(pattern, re.IGNORECASE)
    return np.array([bool(rule.search(name)) for name in names], bool)
