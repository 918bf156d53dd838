#!/usr/bin/env bash
# Set up the environment, lint (ruff, configured in pyproject.toml), then run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check morphjax tests benchmarks
exec .venv/bin/python -m pytest "$@"
