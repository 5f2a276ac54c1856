#!/usr/bin/env bash
# Re-resolve the lock files from requirements/*.in (run after changing a direct requirement).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${POSESYNTH_PYTHON:-python3.11}"
for env in bpy50 bpy42; do
    tmp="$(mktemp -d)"
    "$PYTHON" -m venv "$tmp/venv"
    # lines marked "# no-deps" (mediapipe: see the .in file) are installed without their declared deps
    grep -v '# no-deps' "requirements/$env.in" > "$tmp/deps.in"
    grep '# no-deps' "requirements/$env.in" | sed 's/ *#.*//' > "$tmp/nodeps.in"
    "$tmp/venv/bin/python" -m pip install -q -r "$tmp/deps.in"
    "$tmp/venv/bin/python" -m pip install -q --no-deps -r "$tmp/nodeps.in"
    { echo "# Locked environment ($env): complete, installed with pip --no-deps. Regenerate with scripts/lock.sh."
      "$tmp/venv/bin/pip" freeze --all | grep -v "^pip=="; } \
        > "requirements/lock-$env.txt"  # --all: setuptools too (torch requires >= 77; a new venv has 65)
    rm -rf "$tmp"
    echo "wrote requirements/lock-$env.txt"
done
