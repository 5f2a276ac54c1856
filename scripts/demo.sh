#!/usr/bin/env bash
# Install what is missing (scripts/setup.sh), then run the PoseSynth demo.
# Output goes to out/demo (override: bash scripts/demo.sh --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python -m demo "$@"
