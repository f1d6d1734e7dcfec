#!/usr/bin/env bash
# Install everything the tests need on a fresh Debian 12 machine and run them.
#   bash tools/test.sh [pytest arguments]
# Debian packages: python3-rosidl and python3-empy (the ROS 2 IDL tool chain the interface
# tests run). Python packages: this project with its [test] extra, in .venv.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! /usr/bin/python3 -c "import rosidl_adapter, rosidl_parser, em" 2>/dev/null; then
  as_root=""
  [ "$(id -u)" -ne 0 ] && as_root="sudo"
  $as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $as_root apt-get install -y -qq python3-rosidl python3-empy
fi

python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test]'
exec .venv/bin/python -m pytest "$@"
