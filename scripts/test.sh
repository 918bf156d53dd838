#!/usr/bin/env bash
# Set up the environment, lint (ruff, configured in pyproject.toml), then run the whole test suite.
# Without arguments each test file runs in its own pytest process, two at a time (JOBS=N to change it): much
# of a file's time is tracing and compiling, which one process does largely on one core; the files share
# their compilations through the run's persistent cache. Each file's output is printed when it ends. With
# arguments, one pytest run of those arguments.
set -euo pipefail
cd "$(dirname "$0")/.."
# one OpenBLAS thread unless set (README, "Threads"): JAX's CPU LU of the small Newton systems goes through it
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
bash scripts/setup.sh
# a new, empty compilation cache shared by this run's test files (tests/conftest.py), removed afterwards
MORPHJAX_CACHE="$(mktemp -d -t morphjax-test-cache.XXXXXX)"
export MORPHJAX_CACHE
# a folder the test files share for what is made once per run (tests/conftest.py: the `winglet --quick` run)
MORPHJAX_TEST_SHARED="$(mktemp -d -t morphjax-test-shared.XXXXXX)"
export MORPHJAX_TEST_SHARED
logs="$(mktemp -d -t morphjax-test-logs.XXXXXX)"
trap 'rm -rf "$MORPHJAX_CACHE" "$MORPHJAX_TEST_SHARED" "$logs"' EXIT
.venv/bin/ruff check morphjax tests benchmarks
if [ "$#" -gt 0 ]; then
  .venv/bin/python -m pytest "$@"
  exit
fi
export logs
# the longest files first (the README's file times), so that the two queues end together, test_winglet.py early:
# it makes the suite's one `winglet --quick` run (tests/conftest.py), which test_notebooks.py reads too; then the rest
longest="morphing winglet notebooks solver sensitivity design aeroelastic grid"
{ for name in $longest; do [ -f "tests/test_$name.py" ] && echo "tests/test_$name.py"; done
  printf '%s\n' tests/test_*.py; } | awk '!seen[$0]++' | xargs -P "${JOBS:-2}" -I{} bash -c '
  file="{}"; log="$logs/$(basename "$file").log"
  if .venv/bin/python -m pytest "$file" > "$log" 2>&1; then : ; else echo "$file" >> "$logs/failed"; fi
  cat "$log"' || true
if [ -s "$logs/failed" ]; then
  echo "test files with failures: $(sort "$logs/failed" | tr '\n' ' ')"
  exit 1
fi
echo "all test files passed"
