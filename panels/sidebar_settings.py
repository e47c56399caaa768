"""The sidebar's own settings (scene.contour_mocap_sidebar): the model-contour overlay and what
the Track and Propagate buttons pass to their operators (frame count, motion options)."""

import bpy
from bpy.props import BoolProperty, FloatVectorProperty, IntProperty, PointerProperty


class CONTOUR_MOCAP_PG_sidebar(bpy.types.PropertyGroup):
    show_model_overlay: BoolProperty(
        name="Show Model Contour", default=True,
        description="Draw the reference model's projected silhouette outline and bones over the footage "
                    "in the Clip Editor, for the current frame and pose")
    show_model_bones: BoolProperty(
        name="Bones", default=True,
        description="Also draw the model's bones as lines in the model-contour overlay")
    model_overlay_color: FloatVectorProperty(
        name="Contour Colour", subtype="COLOR", size=4, min=0.0, max=1.0, default=(1.0, 0.55, 0.0, 0.9),
        description="Colour of the model-contour overlay")
    track_frames: IntProperty(
        name="Frames", default=0, min=0,
        description="Frames Track Forward and Propagate Correction run over from the current frame "
                    "(0: Track runs to the clip's end, Propagate up to the neighbouring corrections)")
    track_turns: BoolProperty(
        name="Turns", default=True,
        description="Tracking lets the whole body turn about the vertical (an animal turning towards or away "
                    "from the camera)")
    track_depth: BoolProperty(
        name="Nearer / Farther", default=True,
        description="Tracking lets the body move towards or away from the camera (the animal grows or shrinks "
                    "in the image)")
    track_leg_abduction: BoolProperty(
        name="Leg Abduction", default=False,
        description="Tracking lets the legs swing sideways out of the motion plane")
    track_relabel_legs: BoolProperty(
        name="Relabel Legs", default=True,
        description="When a run ends, each leg pair takes the labelling whose legs move most smoothly over all "
                    "its frames (mends stretches where left and right were exchanged after the legs crossed)")


classes = (CONTOUR_MOCAP_PG_sidebar,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.contour_mocap_sidebar = PointerProperty(type=CONTOUR_MOCAP_PG_sidebar)


def unregister():
    del bpy.types.Scene.contour_mocap_sidebar
    _unregister_classes()
