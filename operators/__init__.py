"""Blender operators: thin wrappers that read Blender data, call core, write Blender data.

Each module lists its `classes` and exposes register()/unregister() made with
bpy.utils.register_classes_factory; MODULES fixes the registration order.
"""

from . import io_formats
from . import reference_model
from . import default_dog
from . import camera
from . import segment
from . import tracking

MODULES = (io_formats, reference_model, default_dog, camera, segment, tracking,)
