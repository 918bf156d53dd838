"""JAX's persistent compilation cache for morphjax's programs.

A solver program takes seconds to tens of seconds to compile (XLA:CPU) and is the same for every case of a
mesh and its settings (the case's numbers are traced). With the cache on, a later process that compiles the
same program reads it from disk instead. The command line turns it on (`morphjax solve`, `sweep`,
`winglet`, `validate`); in Python or a notebook it is one line, `morphjax.cache.enable()`.

Where: the environment variable MORPHJAX_CACHE names the folder; `off` (or 0, none, false) turns the cache
off; unset, the user's cache folder, $XDG_CACHE_HOME/morphjax/jax (default ~/.cache/morphjax/jax).

JAX's cache is keyed by the lowered program, so a process still traces and lowers the solver (about 2 s)
before it can read the compiled one. `stored_program` keeps a case family's lowered program there too
(`jax.export`, in the folder's `morphjax/`), so that a repeated solve skips those as well.
"""

import functools
import hashlib
import os
import warnings
from pathlib import Path

import jax
import jaxlib

from morphjax.io import write_atomic

__all__ = ["enable", "folder", "stored_program"]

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
    compiles a few small ones beside its big one (converting the case's numbers), and reading them is part of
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


@functools.cache
def _source_digest():
    """A digest of morphjax's own source files: a stored program is valid for the code that made it only."""
    digest = hashlib.sha256()
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def stored_program(name, fun, shapes):
    """jit(fun) kept as a program in the cache folder in use (`enable`): (program, its arguments' shapes), or
    None when the cache is off. shapes: a function giving fun's arguments as `jax.ShapeDtypeStruct`s (a
    tuple), called only to make the program. The program is `jax.export`'s serialized StableHLO, in a file
    named by a digest of `name` (which must say everything static that fun's program depends on), the
    versions of jax and jaxlib, the backend, float64 and morphjax's source: a process that finds it calls it
    without tracing fun (its compilation then read from JAX's cache); one that does not exports fun and
    writes the file (atomically). The program is a jitted function of arrays shaped as those arguments, with
    fun's outputs."""
    folder = jax.config.jax_compilation_cache_dir
    if not folder:
        return None
    from jax import export

    key = repr((name, jax.__version__, jaxlib.__version__, jax.default_backend(), jax.config.jax_enable_x64,
                _source_digest()))
    path = Path(folder) / "morphjax" / f"{hashlib.sha256(key.encode()).hexdigest()}.jaxexport"
    exported = None
    if path.is_file():
        try:
            exported = export.deserialize(bytearray(path.read_bytes()))
        except Exception as exc:  # noqa: BLE001 (a damaged file is made again, whatever the damage)
            warnings.warn(f"compilation cache: {path} unreadable ({exc}), made again", stacklevel=2)
    if exported is None:
        exported = export.export(jax.jit(fun))(*shapes())
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, lambda f: f.write(exported.serialize()))
        except OSError as exc:
            warnings.warn(f"compilation cache: cannot write {path} ({exc.strerror})", stacklevel=2)
    args, _ = exported.in_tree.unflatten(exported.in_avals)
    return jax.jit(exported.call), args
