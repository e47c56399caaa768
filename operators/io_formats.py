"""Import and export of ASF, AMC and WGT files (placeholder until the format operators land)."""

import bpy

classes = ()
register, unregister = bpy.utils.register_classes_factory(classes)
