#!/usr/bin/env bash
# Install everything the tests need on a fresh Debian 12 machine and run them.
#   bash tools/test.sh [pytest arguments]
#   TUBE_MODAL_HOGS=2 bash tools/test.sh    # the same with two CPU-bound processes beside it,
#                                           # as on a busy lab PC
# Debian packages: python3-rosidl and python3-empy (the ROS 2 IDL tool chain the interface
# tests run), and what the real ROS 2 tree of ../shared/ros2 needs to run and to build this
# package's interfaces against it (tools/ros2_tree.py extracts and builds it on first use),
# python3-lxml and python3-cryptography for its `ros2 security` (the SROS2 tests), and
# iproute2 for the two-host tests' network namespaces.
# Python packages: this project with its [test] extra, in .venv.
set -euo pipefail
cd "$(dirname "$0")/.."

debs=(python3-rosidl python3-empy python3-numpy python3-yaml python3-lark python3-catkin-pkg
      python3-netifaces python3-psutil python3-packaging python3-argcomplete libssl3
      libpython3.11 python3-pytest cmake g++ make python3-dev python3-lxml python3-cryptography
      iproute2)
missing=()
for deb in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$deb" 2>/dev/null | grep -q "install ok installed" || missing+=("$deb")
done
if [ "${#missing[@]}" -gt 0 ]; then
  as_root=""
  [ "$(id -u)" -ne 0 ] && as_root="sudo"
  $as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $as_root apt-get install -y -qq "${missing[@]}"
fi

source tools/venv.sh
venv_install test
hogs=()
for _ in $(seq 1 "${TUBE_MODAL_HOGS:-0}"); do
  python3 -c 'while True: pass' &
  hogs+=("$!")
done
trap '[ "${#hogs[@]}" -gt 0 ] && kill "${hogs[@]}" 2>/dev/null' EXIT
[ "${#hogs[@]}" -gt 0 ] && echo "running the tests beside ${#hogs[@]} CPU-bound processes"
# Three workers (pytest-xdist) on two cores: most tests wait on processes and DDS rather than
# compute, so a third worker fills the waits; TUBE_MODAL_TEST_WORKERS=0 runs it in one process. One BLAS
# thread per process: two pools of spinning BLAS threads on two cores slow each other down.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# A worker that dies (a fatal signal, SIGTERM) leaves its threads' stacks in this folder
# (test/conftest.py); they are printed after pytest's summary, where the failure is named.
made_crash_dir=""
if [ -z "${TUBE_MODAL_CRASH_DIR:-}" ]; then
  made_crash_dir=$(mktemp -d)
  export TUBE_MODAL_CRASH_DIR="$made_crash_dir"
fi
status=0
.venv/bin/python -m pytest -n "${TUBE_MODAL_TEST_WORKERS:-3}" --dist loadgroup "$@" || status=$?
for last_words in "$TUBE_MODAL_CRASH_DIR"/*.txt; do
  [ -s "$last_words" ] || continue
  echo "== a test process died; its threads at the end ($last_words):"
  cat "$last_words"
  made_crash_dir=""  # kept, with what it says
done
[ -n "$made_crash_dir" ] && rm -rf "$made_crash_dir"
exit "$status"
