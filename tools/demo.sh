#!/usr/bin/env bash
# Install the package into .venv and run the main job on the embedded defaults.
#   bash tools/demo.sh [arguments for the job]
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q .
exec .venv/bin/tube-modal demo "$@"
