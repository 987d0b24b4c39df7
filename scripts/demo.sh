#!/usr/bin/env bash
# Set up a virtual environment and run the demo on the embedded defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet -e .
cranesense demo --out out/demo
