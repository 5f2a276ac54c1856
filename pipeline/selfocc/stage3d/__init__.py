"""Estimator A's 3D stage (paper A sections 3.2, 3.3): mocap views, view classifier, twin GPs, lifting, model files."""
