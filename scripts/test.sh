#!/usr/bin/env bash
# Install everything (scripts/setup.sh) and run every test:
#   1. ruff on the whole tree;
#   2. the full pytest suite in .venv (bpy-free tests, bpy 5.0.1 tests, Blender 3.4 binary tests);
#   3. the bpy tests again in .venv-bpy42 (bpy 4.2 LTS).
# With CI=true (CI sets it) a skipped test fails the run unless tests/conftest.py allow-lists it.
# Extra arguments go to both pytest runs (e.g. -k cameras).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "== ruff"
.venv/bin/ruff check .
echo "== pytest: bpy-free + bpy $(.venv/bin/python -c 'import bpy; print(bpy.app.version_string)' 2>/dev/null) + Blender binary"
.venv/bin/python -m pytest "$@"
# the bpy 4.2 leg fails outright if bpy 4.2 does not import (setup.sh checked it; this shows the error)
BPY42="$(.venv-bpy42/bin/python -c 'import bpy; assert bpy.app.version[:2] == (4, 2), bpy.app.version_string; print(bpy.app.version_string)' | tail -n1)"
echo "== pytest: bpy ${BPY42} (tests marked bpy)"
.venv-bpy42/bin/python -m pytest -m bpy "$@"
