"""Estimator A's evaluation: synthetic test sets, PCK tables, the COCO/MPII photos, the report."""
