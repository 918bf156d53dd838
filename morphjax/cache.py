"""JAX's persistent compilation cache for morphjax's programs.

A solver program takes seconds to tens of seconds to compile (XLA:CPU) and is the same for every case of a
mesh and its settings (the case's numbers are traced). With the cache on, a later process that compiles the
same program reads it from disk instead. The command line turns it on (`morphjax solve`, `sweep`,
`winglet`, `validate`); in Python or a notebook it is one line, `morphjax.cache.enable()`.

Where: the environment variable MORPHJAX_CACHE names the folder; `off` (or 0, none, false) turns the cache
off; unset, the user's cache folder, $XDG_CACHE_HOME/morphjax/jax (default ~/.cache/morphjax/jax).
"""

import os
import warnings
from pathlib import Path

import jax

__all__ = ["enable", "folder"]

OFF = ("off", "0", "none", "false", "no")


def folder():
    """The cache folder the environment asks for (MORPHJAX_CACHE, else the user's cache folder), or None
    when MORPHJAX_CACHE turns the cache off."""
    path = os.environ.get("MORPHJAX_CACHE", "").strip()
    if path.lower() in OFF:
        return None
    if path:
        return Path(path).expanduser()
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "morphjax" / "jax"


def enable(path=None):
    """Turn JAX's persistent compilation cache on in `path` (default `folder()`; nothing when that says
    off) and return the folder in use, or None. A cache the process already uses (set by its host through
    `jax_compilation_cache_dir`) is left as it is. Every program is stored, also those that compile in
    under a second (JAX's `jax_persistent_cache_min_compile_time_secs`, 1 s by default, set to 0): a solve
    compiles a few small ones beside its big one (the result's strain check, 0.4 s), and reading them is
    what lets a repeated `morphjax solve` start in a few seconds."""
    if jax.config.jax_compilation_cache_dir:
        return Path(jax.config.jax_compilation_cache_dir)
    path = folder() if path is None else Path(path).expanduser()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        warnings.warn(f"compilation cache off: cannot create {path} ({exc.strerror})", stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path
