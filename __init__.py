"""Contour Mocap: keyframed skeletal animation of an animal from one video.

The package root imports nothing from Blender at import time, so that the fitting core
(`contour_mocap.core`) stays usable, and testable, without bpy. Blender calls register().
"""


def register():
    from . import registration
    registration.register()


def unregister():
    from . import registration
    registration.unregister()
