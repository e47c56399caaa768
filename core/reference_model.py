"""The reference model the tracker fits: skeleton, skin mesh, weights and components together.

All coordinates are in the armature's space. Built from an ASF + OBJ + WGT set by
`from_files`, or from a Blender rig by operators/rig_bridge.reference_from_armature.
"""

from dataclasses import dataclass

import numpy as np

from .components import LEGS, NO_COMPONENT, assign_components, COMPONENT_NAMES
from .errors import InputError
from .skeleton import Skeleton, joint_positions, forward_kinematics, rest_basis
from .skinning import SkinWeights


@dataclass
class ReferenceModel:
    skeleton: Skeleton
    vertices: np.ndarray     # (V, 3) rest positions, armature space
    triangles: np.ndarray    # (T, 3) vertex indices
    skin: SkinWeights        # joints index skeleton bones
    components: np.ndarray   # (J,) component id per bone, core.components numbering

    def __post_init__(self):
        if len(self.skin.joints) != len(self.vertices):
            raise InputError(f"the skin weights cover {len(self.skin.joints)} vertices, the mesh has {len(self.vertices)}")
        missing = [COMPONENT_NAMES[c] for c in LEGS if not (self.components == c).any()]
        if missing:
            raise InputError(f"the reference model has no {', '.join(missing)}: the tracker needs four legs "
                             "(check the bone names, or set components by hand)")


def weighted_bones(skin, bone_count):
    """(J,) whether any vertex has weight on the bone."""
    weighted = np.zeros(bone_count, bool)
    weighted[skin.joints[skin.weights > 0]] = True
    return weighted


def default_components(skeleton, skin):
    """Components from names and hierarchy, for bones that move skin."""
    heads, tails = joint_positions(skeleton, forward_kinematics(skeleton, rest_basis(len(skeleton))))
    return assign_components(skeleton.names, skeleton.parents, deform=skeleton.deform,
                             weighted=weighted_bones(skin, len(skeleton)), heads=heads, tails=tails)
