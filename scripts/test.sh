#!/usr/bin/env bash
# Run the whole test suite (model, io, capture, render and GUI tests) under a virtual X server.
# Usage: bash scripts/test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
PYBIN=${PYBIN:-.venv/bin/python}
exec xvfb-run -a -s "-screen 0 1280x1024x24" "$PYBIN" -m pytest "$@"
