#!/usr/bin/env bash
# Install the test dependencies (Debian chromium for the browser tests included) and run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  fi
fi
# torch: the CPU build (pinned: an open range would fetch a multi-GB CUDA build), then the
# project with its test, lint, real-model and cluster (ray) extras, then Depth Anything 3
# without its GUI / CUDA requirements, so the adapter tests run the real network with random
# weights.
python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[test,dev,models,cluster]"
python -m pip install -q --no-deps depth-anything-3==0.1.1
# The tests run in up to 4 processes (one per core; pytest-xdist), a test file per process so
# its module fixtures are built once; FFINIT_TEST_JOBS=1 runs them in this process.
jobs="${FFINIT_TEST_JOBS:-$(python -c 'import os; print(min(4, len(os.sched_getaffinity(0))))')}"
if [ "$jobs" -gt 1 ]; then
  python -m pytest -q -n "$jobs" --dist loadfile "$@"
else
  python -m pytest -q "$@"
fi
