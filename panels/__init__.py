"""Sidebar panels (tab "Mocap") in the Clip Editor and the 3D Viewport."""

MODULES = ()
