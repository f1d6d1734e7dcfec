#!/usr/bin/env bash
# Install the package into .venv and run the main job on the embedded defaults.
#   bash tools/demo.sh [arguments for the job]
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/venv.sh
venv_install
exec .venv/bin/tube-modal demo "$@"
