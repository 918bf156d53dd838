import os

import jax

import morphjax  # noqa: F401  (float64)

# Compiled programs are shared between the tests and the CLI (in-process and subprocesses) of one run.
CACHE = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "jax"))
os.environ["MORPHJAX_CACHE"] = CACHE
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
