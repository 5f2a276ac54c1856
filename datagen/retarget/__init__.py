"""Retargeting (bpy-free): a Motion onto any body rig with a bone map (transfer), the target rig, and quality checks."""
