#!/usr/bin/env bash
# Set up the environment, lint (ruff, configured in pyproject.toml), then run the whole test suite.
# Without arguments each test file runs in its own pytest process (the files share compilations through the
# run's persistent cache); with arguments, one pytest run of those arguments.
set -euo pipefail
cd "$(dirname "$0")/.."
# one OpenBLAS thread unless set (README, "Threads"): JAX's CPU LU of the small Newton systems goes through it
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
bash scripts/setup.sh
# a new, empty compilation cache shared by this run's test files (tests/conftest.py), removed afterwards
MORPHJAX_CACHE="$(mktemp -d -t morphjax-test-cache.XXXXXX)"
export MORPHJAX_CACHE
trap 'rm -rf "$MORPHJAX_CACHE"' EXIT
.venv/bin/ruff check morphjax tests benchmarks
if [ "$#" -gt 0 ]; then
  .venv/bin/python -m pytest "$@"
  exit
fi
failed=()
for file in tests/test_*.py; do
  .venv/bin/python -m pytest "$file" || failed+=("$file")
done
if [ "${#failed[@]}" -gt 0 ]; then
  echo "test files with failures: ${failed[*]}"
  exit 1
fi
echo "all test files passed"
