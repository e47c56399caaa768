"""The paper's seven components (head, torso, four legs, tail), assigned to bones automatically.

Left and right come from bone names; everything else from the hierarchy: the spine is the path
from the root to the head bone, the head component starts at the first neck bone, a limb is a
sided subtree hanging off the spine, and of the two limbs on one side the one branching nearer
the head is the foreleg (CMU's clavicle off the thorax, the Fox's arm off Spine02, the Husky's
FrontShoulder off Torso2), the one nearer the pelvis the hind leg. Bones outside the main tree
(the Quaternius rigs' IK foot bones that carry the paws) join the component of the nearest
main-tree bone on their side. Bones that move no skin (pole targets, control bones) get no
component. The result is one int per bone, editable through `overrides`.
"""

import re

import numpy as np

from .errors import InputError

HEAD, TORSO, LEFT_FORELEG, RIGHT_FORELEG, LEFT_HIND_LEG, RIGHT_HIND_LEG, TAIL = range(7)
NO_COMPONENT = -1
COMPONENT_NAMES = ("head", "torso", "left foreleg", "right foreleg", "left hind leg", "right hind leg", "tail")
LEGS = (LEFT_FORELEG, RIGHT_FORELEG, LEFT_HIND_LEG, RIGHT_HIND_LEG)

LEFT, CENTRE, RIGHT = 1, 0, -1

_LEFT_NAME = re.compile(r"left|(^|[._\-\s])l([._\-\s]|\d|$)|[._\-]l(\.\d+)?$", re.IGNORECASE)
_RIGHT_NAME = re.compile(r"right|(^|[._\-\s])r([._\-\s]|\d|$)|[._\-]r(\.\d+)?$", re.IGNORECASE)
_HEAD_NAME = re.compile(r"head|skull|cranium", re.IGNORECASE)
_NECK_NAME = re.compile(r"neck", re.IGNORECASE)
_TAIL_NAME = re.compile(r"tail", re.IGNORECASE)
_FORE_NAME = re.compile(r"front|fore|arm|hand|humer|clavic|radius|ulna|wrist", re.IGNORECASE)
_HIND_NAME = re.compile(r"hind|back|rear|thigh|femur|tibia|hip|pelvi", re.IGNORECASE)


def bone_sides(names):
    """(J,) LEFT, RIGHT or CENTRE from names: Left/Right words, .L/_R/L_ affixes, and CMU's
    one-letter prefix (lfemur/rfemur) only when the partner name exists (so 'lowerback' stays centre)."""
    lookup = set(names)
    sides = np.zeros(len(names), np.int64)
    for i, name in enumerate(names):
        left, right = bool(_LEFT_NAME.search(name)), bool(_RIGHT_NAME.search(name))
        if left != right:
            sides[i] = LEFT if left else RIGHT
        elif re.match(r"^[lr][a-z]", name) and ("rl"[name[0] == "r"] + name[1:]) in lookup:
            sides[i] = LEFT if name[0] == "l" else RIGHT
    return sides


def _descendants(parents, bone):
    members, frontier = [bone], [bone]
    while frontier:
        frontier = [int(c) for c in np.flatnonzero(np.isin(parents, frontier))]
        members += frontier
    return members


def _path_to_root(parents, bone):
    path = [bone]
    while parents[path[-1]] >= 0:
        path.append(int(parents[path[-1]]))
    return path[::-1]


def _segment_distance(point, heads, tails):
    axis = tails - heads
    length2 = np.maximum((axis * axis).sum(axis=1), 1e-30)
    u = np.clip(((point - heads) * axis).sum(axis=1) / length2, 0.0, 1.0)
    return np.linalg.norm(heads + u[:, None] * axis - point, axis=1)


def _find_head(names, parents, sides, included):
    named = [i for i in range(len(names)) if included[i] and sides[i] == CENTRE and _HEAD_NAME.search(names[i])]
    if named:
        depth = np.array([len(_path_to_root(parents, i)) for i in named])
        return named[int(np.argmin(depth))]
    # no head by name: the deepest centre bone that is not in a tail
    best, best_depth = None, -1
    for i in range(len(names)):
        if included[i] and sides[i] == CENTRE and not _TAIL_NAME.search(names[i]):
            path = _path_to_root(parents, i)
            if all(sides[p] == CENTRE for p in path) and len(path) > best_depth:
                best, best_depth = i, len(path)
    if best is None:
        raise InputError("cannot find the head: no centre bone to build the spine from")
    return best


def _fore_or_hind(attach, names, roots, heads, head_point):
    """For the limbs of one side: True where the limb is a foreleg."""
    fore = np.zeros(len(roots), bool)
    if not roots:
        return fore
    order = sorted(range(len(roots)), key=lambda k: attach[k])
    if len(roots) >= 2 and attach[order[0]] != attach[order[-1]]:
        fore[order[-1]] = True
        for k in order[1:-1]:  # extra limbs join the nearer end
            fore[k] = attach[k] - attach[order[0]] > attach[order[-1]] - attach[k]
        return fore
    for k, root in enumerate(roots):
        by_name = bool(_FORE_NAME.search(names[root])), bool(_HIND_NAME.search(names[root]))
        if by_name[0] != by_name[1]:
            fore[k] = by_name[0]
        elif heads is not None and len(roots) >= 2:
            distances = [np.linalg.norm(heads[r] - head_point) for r in roots]
            fore[k] = distances[k] == min(distances)
    return fore


def assign_components(names, parents, *, deform=None, weighted=None, heads=None, tails=None, overrides=None):
    """(J,) component per bone (NO_COMPONENT for bones that move no skin).

    names, parents: the hierarchy. deform: Blender's use_deform per bone; weighted: whether any
    vertex has weight on the bone (when the mesh is known). heads/tails (J,3): rest positions,
    used to attach bones outside the main tree (IK foot bones) to the nearest leg.
    overrides: {bone name: component} applied last.
    """
    names = list(names)
    parents = np.asarray(parents, np.int64)
    count = len(names)
    included = np.ones(count, bool)
    if deform is not None:
        included &= np.asarray(deform, bool)
    if weighted is not None:
        included &= np.asarray(weighted, bool)
    sides = bone_sides(names)
    components = np.full(count, NO_COMPONENT, np.int64)

    head = _find_head(names, parents, sides, included)
    spine = _path_to_root(parents, head)
    main_root = spine[0]
    main_tree = set(_descendants(parents, main_root))
    spine_index = {bone: k for k, bone in enumerate(spine)}

    neck = next((b for b in spine if _NECK_NAME.search(names[b])), head)
    for bone in _descendants(parents, neck):
        components[bone] = HEAD

    tail_roots = [i for i in main_tree if sides[i] == CENTRE and _TAIL_NAME.search(names[i])
                  and not (parents[i] >= 0 and _TAIL_NAME.search(names[parents[i]]))]
    for root in tail_roots:
        for bone in _descendants(parents, root):
            if components[bone] == NO_COMPONENT:
                components[bone] = TAIL

    def nearest_spine(bone):
        node = int(parents[bone])
        while node >= 0 and node not in spine_index:
            node = int(parents[node])
        return spine_index.get(node, -1)

    head_point = None if heads is None else np.asarray(heads, float)[head]
    for side, (fore_component, hind_component) in ((LEFT, (LEFT_FORELEG, LEFT_HIND_LEG)),
                                                   (RIGHT, (RIGHT_FORELEG, RIGHT_HIND_LEG))):
        roots = [i for i in sorted(main_tree) if sides[i] == side and components[i] == NO_COMPONENT
                 and (parents[i] < 0 or sides[parents[i]] != side)
                 and included[_descendants(parents, i)].any()]
        attach = [nearest_spine(r) for r in roots]
        fore = _fore_or_hind(attach, names, roots, None if heads is None else np.asarray(heads, float), head_point)
        for root, is_fore in zip(roots, fore):
            for bone in _descendants(parents, root):
                if components[bone] == NO_COMPONENT:
                    components[bone] = fore_component if is_fore else hind_component

    for bone in main_tree:
        if components[bone] == NO_COMPONENT and sides[bone] == CENTRE:
            components[bone] = TORSO

    _attach_outside_bones(names, parents, sides, main_tree, components, included, heads, tails)
    components[~included] = NO_COMPONENT
    for name, component in (overrides or {}).items():
        if not NO_COMPONENT <= component < len(COMPONENT_NAMES):
            raise InputError(f"component {component} for bone {name!r} is not one of 0..6 or -1")
        components[names.index(name)] = component
    return components


def _attach_outside_bones(names, parents, sides, main_tree, components, included, heads, tails):
    """Roots outside the main tree take the component of the nearest main-tree bone of their side
    (by rest geometry), or, without geometry, the leg their name suggests; children inherit."""
    outside_roots = [i for i in range(len(names)) if parents[i] < 0 and i not in main_tree]
    for root in outside_roots:
        side = sides[root]
        candidates = [b for b in sorted(main_tree) if components[b] != NO_COMPONENT and included[b]
                      and (side == CENTRE or sides[b] == side)]
        component = NO_COMPONENT
        if heads is not None and tails is not None and candidates:
            heads_, tails_ = np.asarray(heads, float), np.asarray(tails, float)
            distance = _segment_distance(heads_[root], heads_[candidates], tails_[candidates])
            component = components[candidates[int(np.argmin(distance))]]
        elif side != CENTRE:
            fore, hind = bool(_FORE_NAME.search(names[root])), bool(_HIND_NAME.search(names[root]))
            if fore != hind:
                component = (LEFT_FORELEG if fore else LEFT_HIND_LEG) + (side == RIGHT)
        for bone in _descendants(parents, root):
            components[bone] = component
