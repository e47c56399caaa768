"""Settings stored in the .blend.

Per bone (on the armature's Bone, so they travel with the armature data): the body component the
bone belongs to, whether it is locked (the paper's pelvis and sacrum never rotate) and its
symmetric partner. Per armature object: the skinned mesh that is the reference model's skin.
Registered property groups are stored as ID properties, so a .blend saved with them opens, and
keeps them, in a Blender without this extension.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, PointerProperty, StringProperty

# Order and identifiers match core.components (index = component id).
COMPONENT_ITEMS = (
    ("HEAD", "Head", "Head and neck"),
    ("TORSO", "Torso", "Pelvis, spine and chest"),
    ("FORELEG_L", "Left Foreleg", "Left front leg"),
    ("FORELEG_R", "Right Foreleg", "Right front leg"),
    ("HINDLEG_L", "Left Hind Leg", "Left back leg"),
    ("HINDLEG_R", "Right Hind Leg", "Right back leg"),
    ("TAIL", "Tail", "Tail"),
    ("NONE", "None", "Not part of the contour (helper bones)"),
)


class CONTOUR_MOCAP_PG_bone(bpy.types.PropertyGroup):
    component: EnumProperty(
        name="Component", items=COMPONENT_ITEMS, default="NONE",
        description="Body component whose contour this bone's skin belongs to",
    )
    locked: BoolProperty(
        name="Locked", default=False,
        description="The tracker never rotates this bone (the paper locks pelvis and sacrum)",
    )
    mirror: StringProperty(
        name="Symmetric Bone",
        description="The bone mirroring this one: scaling one scales the other identically",
    )


def _is_mesh(_self, obj):
    return obj.type == "MESH"


class CONTOUR_MOCAP_PG_rig(bpy.types.PropertyGroup):
    is_reference: BoolProperty(
        name="Reference Model", default=False,
        description="This armature has been set up as the tracker's reference model",
    )
    mesh: PointerProperty(
        name="Skin", type=bpy.types.Object, poll=_is_mesh,
        description="The skinned mesh whose projected contour the tracker matches",
    )


classes = (CONTOUR_MOCAP_PG_bone, CONTOUR_MOCAP_PG_rig)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Bone.contour_mocap = PointerProperty(type=CONTOUR_MOCAP_PG_bone)
    bpy.types.Object.contour_mocap_rig = PointerProperty(type=CONTOUR_MOCAP_PG_rig)


def unregister():
    del bpy.types.Object.contour_mocap_rig
    del bpy.types.Bone.contour_mocap
    _unregister_classes()
