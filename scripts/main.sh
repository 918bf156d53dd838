#!/usr/bin/env bash
# Set up the environment and run the main job: the ATR 42-300 morphing-winglet study, results in winglet/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/morphjax winglet -o winglet "$@"
