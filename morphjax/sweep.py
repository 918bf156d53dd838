"""Sweeps over many flight points (or morph states) at once: `jax.vmap` of the whole solve, sharded across all
visible devices with `jax.shard_map`, chunked on the host with a progress bar and a checkpoint file.

A point's function is any pure function of one point, typically `case_function(..., with_status=True)`;
under `jax.vmap` each point keeps its own Newton and continuation path (the solver's queue, `solver._queue`,
iterates `solver.lanes(n)` points at a time and gives a finished point's lane to the next one), so a point
that fails (diverges, cannot be trimmed) is reported by its own status and leaves the others untouched, and
a few points with long paths do not make the whole batch wait. On CPU,
`XLA_FLAGS=--xla_force_host_platform_device_count=N` (set before JAX starts) gives N host devices to shard over.

Host devices and the intra-op thread pool: all host devices share one XLA:CPU intra-op pool, of as many threads
as CPU cores unless `NPROC` says otherwise, and each device runs its program on a thread of it. jaxlib 0.10's
batched LAPACK kernels (LU, triangular solve, ...) split a large enough batch (batch x n^3 >= 2e5, e.g. 3 or
more 48 x 48 LUs) into tasks on that pool and block the calling pool thread until they are done: when every
pool thread is such a caller (2 devices on 2 cores, each in a batched LU at the same moment), nobody runs the
tasks and the sweep hangs for ever. So this module (imported by morphjax before anything creates JAX's CPU
client) sets `NPROC` (unless set) to max(cores, 2 N) for N > 1 forced host devices, leaving pool threads free
for the tasks; and `sharded` declines to shard over host devices that share a pool of no more threads than
devices (it warns and runs on the first device: slower, but it cannot hang).
"""

import functools
import hashlib
import os
import re
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from morphjax.io import write_npz

AXIS = "points"


def _forced_host_devices():
    """Host devices JAX is asked for (XLA_FLAGS, JAX_NUM_CPU_DEVICES), read from the environment."""
    counts = re.findall(r"--xla_force_host_platform_device_count=(\d+)", os.environ.get("XLA_FLAGS", ""))
    n = int(counts[-1]) if counts else 1
    try:
        return max(n, int(os.environ.get("JAX_NUM_CPU_DEVICES", "1")))
    except ValueError:
        return n


def _cores():
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


if _forced_host_devices() > 1:  # effective only before JAX creates its CPU client (see the module docstring)
    os.environ.setdefault("NPROC", str(max(_cores(), 2 * _forced_host_devices())))


def _intra_op_threads():
    """Threads of this process's XLA:CPU intra-op pool (named tf_XLAEigen), or None where unknown (not Linux)."""
    names = []
    for comm in Path("/proc/self/task").glob("*/comm"):
        try:
            names.append(comm.read_text().strip())
        except OSError:  # a thread that just ended
            pass
    return sum(name == "tf_XLAEigen" for name in names) or None


def sharded(fun, devices=None, ordered=False):
    """jit(shard_map(vmap(fun))): a function of a batch of points (leading axis), split evenly across
    `devices` (default: all visible ones); each device solves its share as one vmapped batch, or, ordered,
    one point after the other, each from its predecessor's state (`ordered_points`). The batch size must be a
    multiple of the number of devices (`sweep` pads it). Cached: the same fun and devices give the same
    compiled function."""
    return _sharded(fun, tuple(devices if devices is not None else jax.devices()), ordered)


def ordered_points(fun, points):
    """fun over a batch of points in order (`case_function`'s f.solve), the first cold, each other one
    warm-started from the state of the last point before it that converged (of the first, converged or
    not, until one has). A warm start that fails is redone cold, counted in `status.fallback`. Returns what
    vmap(fun) would (y, or (y, status) for with_status)."""
    first = jax.tree_util.tree_map(lambda a: a[0], points)
    y, status, state = fun.solve(first)

    def step(state, point):
        y, status, new = fun.solve(point, state)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(status.converged, a, b), new, state), (y, status)

    rest = jax.tree_util.tree_map(lambda a: a[1:], points)
    _, (ys, statuses) = jax.lax.scan(step, state, rest)
    y, status = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), (y, status), (ys, statuses))
    return (y, status) if fun.with_status else y


@functools.lru_cache(maxsize=32)
def _sharded(fun, devices, ordered=False):
    if len(devices) > 1 and all(d.platform == "cpu" for d in devices):
        threads = _intra_op_threads()
        if threads is not None and threads <= len(devices):
            warnings.warn(f"{len(devices)} host devices share an intra-op pool of {threads} threads, on which "
                          "concurrent batched LAPACK calls can deadlock: running on one device. Set NPROC (e.g. "
                          f"NPROC={2 * len(devices)}) before JAX creates its CPU client.", RuntimeWarning,
                          stacklevel=3)
            return _sharded(fun, devices[:1], ordered)
    mesh = Mesh(np.asarray(devices), (AXIS,))
    spec = PartitionSpec(AXIS)
    batch = functools.partial(ordered_points, fun) if ordered else jax.vmap(fun)
    # check_vma=False: the solver's while loops start from constants that become device-varying
    return jax.jit(jax.shard_map(batch, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False))


def sweep(fun, points, chunk_size=None, devices=None, progress=True, checkpoint=None, ordered=False):
    """fun over every point of `points` (an array or pytree of arrays, leading axis n): the stacked
    outputs, as numpy arrays.

    ordered: the points are a path (e.g. increasing speeds); each device's share of each chunk is solved
    point after point, each warm-started from its predecessor's converged state (`ordered_points`; fun must
    be a `case_function`), with the same answers as cold solves and fewer Newton iterations.

    chunk_size: points per batch (default: all at once); each chunk runs as one sharded, vmapped batch,
    padded with copies of its last point to a multiple of the device count. progress: a tqdm bar over the
    chunks. checkpoint: a .npz path; finished chunks are saved there after each chunk, and a sweep restarted
    with the same points and chunk size continues where it stopped.
    """
    from tqdm.auto import tqdm

    devices = list(devices if devices is not None else jax.devices())
    leaves, treedef = jax.tree_util.tree_flatten(points)
    leaves = [np.asarray(a) for a in leaves]
    n = leaves[0].shape[0]
    chunk_size = min(chunk_size or n, n)
    starts = list(range(0, n, chunk_size))
    out_tree = jax.tree_util.tree_structure(jax.eval_shape(fun, treedef.unflatten([a[0] for a in leaves])))
    key = _fingerprint(leaves, chunk_size)
    done = _load(checkpoint, key) if checkpoint else {}
    batch = sharded(fun, devices, ordered)
    for start in tqdm(starts, disable=not progress, desc="sweep", unit="chunk"):
        if start in done:
            continue
        stop = min(start + chunk_size, n)
        pad = -(stop - start) % len(devices)
        chunk = [np.concatenate([a[start:stop], np.repeat(a[stop - 1:stop], pad, axis=0)]) for a in leaves]
        out = jax.tree_util.tree_leaves(batch(treedef.unflatten([jnp.asarray(a) for a in chunk])))
        done[start] = [np.asarray(a)[:stop - start] for a in out]
        if checkpoint:
            _save(checkpoint, key, done)
    stacked = [np.concatenate([done[s][i] for s in starts]) for i in range(out_tree.num_leaves)]
    return out_tree.unflatten(stacked)


def _fingerprint(leaves, chunk_size):
    h = hashlib.sha256(str(chunk_size).encode())
    for a in leaves:
        h.update(str((a.shape, a.dtype)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _load(path, key):
    """Finished chunks {start: [leaves]} of a checkpoint written for the same points, else {}."""
    path = Path(path)
    if not path.exists():
        return {}
    with np.load(path) as data:
        if str(data["key"]) != key:
            return {}
        done = {}
        for name in data.files:
            if name != "key":
                start, i = map(int, name.split("_"))
                done.setdefault(start, {})[i] = data[name]
    return {s: [leaves[i] for i in sorted(leaves)] for s, leaves in done.items()}


def _save(path, key, done):
    """Atomic (morphjax.io): an interruption leaves the previous checkpoint whole."""
    write_npz(path, key=key, **{f"{s}_{i}": a for s, leaves in done.items() for i, a in enumerate(leaves)})
