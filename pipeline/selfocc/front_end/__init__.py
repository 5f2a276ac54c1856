"""Estimator A's 2D front ends: part detector + pictorial structures (+ self-occlusion step), MediaPipe."""
