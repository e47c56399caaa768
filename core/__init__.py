"""The fitting core: numpy and OpenCV only, never bpy. Functions take and return arrays."""
