"""Command lines of both estimators (``python -m pipeline ...`` and the per-module entry points)."""
