"""Sidebar panels (tab "Mocap") in the Clip Editor and the 3D Viewport, and the model-contour
overlay drawn over the footage; sidebar_settings first (the panels and the overlay read it)."""

from . import sidebar_settings
from . import sidebar
from . import model_overlay

MODULES = (sidebar_settings, sidebar, model_overlay)
