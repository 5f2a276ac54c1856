"""Core: camera models and calibration, geometry, files (atomic writes, the JSON reader), paths."""
