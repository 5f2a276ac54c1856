"""Rendering maths (bpy-free): image warps, Blender pinhole settings, colour/depth conversions, skeleton drawing."""
