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
python -m pytest -q "$@"
