"""Sweeps over many flight points (or morph states) at once: `jax.vmap` of the whole solve, sharded across
this process's devices with `jax.shard_map`, split over several processes (`jax.distributed`), chunked on
the host with a progress bar and a checkpoint file.

A point's function is any pure function of one point, typically `case_function(..., with_status=True)`;
under `jax.vmap` each point keeps its own Newton and continuation path (the solver's queue, `lanes.queue`,
iterates `lanes.lanes(n)` points at a time and gives a finished point's lane to the next one), so a point
that fails (diverges, cannot be trimmed) is reported by its own status and leaves the others untouched, and
a few points with long paths do not make the whole batch wait.

Host devices and the intra-op thread pool: on CPU, `host_devices(n)` (or
`XLA_FLAGS=--xla_force_host_platform_device_count=n`, set before JAX starts) gives n host devices to shard
over. They share one XLA:CPU intra-op pool, of as many threads as CPU cores unless `NPROC` says otherwise,
and each device runs its program on a thread of it. jaxlib 0.10's batched LAPACK kernels (LU, triangular
solve, ...) split a large enough batch (batch x n^3 >= 2e5, e.g. 3 or more 48 x 48 LUs) into tasks on that
pool and block the calling pool thread until they are done: when every pool thread is such a caller (2
devices on 2 cores, each in a batched LU at the same moment), nobody runs the tasks and the sweep hangs for
ever. So `host_devices` also sets `NPROC` (unless set) to max(cores, 2 n), leaving pool threads free for the
tasks (the `morphjax` command does the same for forced host devices asked for in its environment); and
`sharded` declines to shard over host devices that share a pool of no more threads than devices (it warns
and runs on the first device: slower, but it cannot hang). Importing this module changes nothing.

Several processes (one per host on a cluster, or several on one machine): `initialize` starts
`jax.distributed` before anything else uses JAX; `sweep` then cuts every chunk into one share per
process and the processes take the shares from a queue (`morphjax.processes`). Process 0 alone reads
and writes the checkpoint (the chunks are the same whatever the process count, so a sweep interrupted
with N processes resumes with any number); every process returns the whole result.
"""

import functools
import hashlib
import itertools
import os
import re
import sys
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from morphjax.io import write_npz
from morphjax.processes import ProcessLost, broadcast_done, initialize, local_cores, same_sweep, work_queue

# ProcessLost, initialize and local_cores: from morphjax.processes, where they live, and documented here
__all__ = ["ProcessLost", "host_devices", "host_threads", "initialize", "local_cores", "ordered_points",
           "path_weights", "requested_host_devices", "sharded", "sweep"]

AXIS = "points"
_SWEEPS = itertools.count()  # this process's multi-process sweeps, numbered alike in every process (their keys)


def requested_host_devices():
    """Host devices JAX is asked for in the environment (XLA_FLAGS, JAX_NUM_CPU_DEVICES)."""
    counts = re.findall(r"--xla_force_host_platform_device_count=(\d+)", os.environ.get("XLA_FLAGS", ""))
    n = int(counts[-1]) if counts else 1
    try:
        return max(n, int(os.environ.get("JAX_NUM_CPU_DEVICES", "1")))
    except ValueError:
        return n


def host_threads(devices):
    """Threads XLA:CPU's intra-op pool needs so that `devices` host devices cannot deadlock in batched LAPACK
    calls: max(cores, 2 devices) (module docstring)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(cores, 2 * devices)


def host_devices(n):
    """Opt in to n host (CPU) devices in this process, for sweeps sharded over its cores: sets JAX's
    `jax_num_cpu_devices` to n and, unless set, the environment's `NPROC` to `host_threads(n)`. Changes this
    process's JAX configuration and environment; call it before anything starts JAX's backend (the first
    array, `jax.devices()`), else RuntimeError."""
    jax.config.update("jax_num_cpu_devices", int(n))  # raises once the backend has started
    if n > 1:
        os.environ.setdefault("NPROC", str(host_threads(n)))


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
    `devices` (default: this process's devices); each device solves its share as one vmapped batch, or,
    ordered, one point after the other, each warm-started from the states before it (`ordered_points`). The
    batch size must be a multiple of the number of devices (`sweep` pads it). Cached: the same fun and
    devices give the same compiled function."""
    return _sharded(fun, tuple(devices if devices is not None else jax.local_devices()), ordered)


def ordered_points(fun, points):
    """fun over a batch of points in order (`case_function`'s f.solve), the first cold, each other one
    warm-started from its predecessors: from the state of the last point before it that converged (of the
    first, converged or not, until one has), or, where fun has `extrapolate` (a `case_function`), from a
    polynomial extrapolation of the last converged states to the point along the path (`path_weights`, the
    path parameter the distance between points in input space). Its degree is the one (up to
    `PATH_POINTS` - 1) that would have predicted the last converged point best (the states' largest change
    relative to their size), so that a fine, smooth sweep gets a high degree and a coarse one a low
    degree. On the 64-speed sweep of the HALE wing (bench_sensitivity) the start is then within about
    1e-9 m of the equilibrium (degree 6 or 7) and most points take one Newton iteration (`solver`: a
    first increment within 1e-10 of the span is the last one). A warm start that fails is redone cold,
    counted in `status.fallback`. Returns what vmap(fun) would (y, or (y, status) for with_status)."""
    leaves = [a.reshape(a.shape[0], -1) for a in jax.tree_util.tree_leaves(points)]
    flat = jnp.concatenate(leaves, axis=1)
    t = jnp.concatenate([jnp.zeros(1), jnp.cumsum(jnp.linalg.norm(jnp.diff(flat, axis=0), axis=1))])
    extrapolate = getattr(fun, "extrapolate", None)
    first = jax.tree_util.tree_map(lambda a: a[0], points)
    y, status, state = fun.solve(first)
    history = jax.tree_util.tree_map(lambda a: jnp.stack([a] * PATH_POINTS), state)
    orders = jnp.arange(1, PATH_POINTS + 1)  # points used: degree + 1
    known = (jnp.full(PATH_POINTS, t[0]), status.converged.astype(int), jnp.array(PATH_POINTS))

    def step(carry, point_t):
        history, (ts, count, order) = carry
        point, tk = point_t
        if extrapolate is None:
            y, status, new = fun.solve(point, jax.tree_util.tree_map(lambda a: a[-1], history))
        else:
            weights = jax.vmap(lambda m: path_weights(ts, jnp.minimum(m, count), tk))(orders)
            starts = extrapolate(history, weights)
            y, status, new = fun.solve(point, jax.tree_util.tree_map(lambda a: a[order - 1], starts))
            best = jnp.argmin(jnp.where(orders <= count, _relative_change(starts, new), jnp.inf)) + 1
            order = jnp.where(status.converged, best, order)
        pushed = jax.tree_util.tree_map(lambda h, a: jnp.concatenate([h[1:], a[None]]), history, new)
        history = jax.tree_util.tree_map(lambda a, b: jnp.where(status.converged, a, b), pushed, history)
        ts = jnp.where(status.converged, jnp.append(ts[1:], tk), ts)
        count = jnp.where(status.converged, jnp.minimum(count + 1, PATH_POINTS), count)
        return (history, (ts, count, order)), (y, status)

    rest = jax.tree_util.tree_map(lambda a: a[1:], points)
    _, (ys, statuses) = jax.lax.scan(step, (history, known), (rest, t[1:]))
    y, status = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), (y, status), (ys, statuses))
    return (y, status) if fun.with_status else y


def _relative_change(states, state):
    """max over the leaves of |s_i - state|_inf / |state|_inf for each of the states s_i (leading axis)."""
    def change(a, b):
        a, b = a.reshape(a.shape[0], -1), b.reshape(1, -1)
        return jnp.max(jnp.abs(a - b), axis=1, initial=0.0) / (jnp.max(jnp.abs(b), initial=0.0) + 1e-300)

    return jnp.max(jnp.stack(jax.tree_util.tree_leaves(jax.tree_util.tree_map(change, states, state))), axis=0)


PATH_POINTS = 8  # converged states an ordered sweep may extrapolate from (degree at most 7)
MAX_PATH_STEP = 2.0  # extrapolate at most this many times the last spacing beyond the last known point


def path_weights(ts, count, t):
    """Lagrange weights (k,) that extrapolate the last `count` known points at path parameters ts (k,)
    (increasing, the last the newest) to t, polynomially of degree count - 1 (at most k - 1); the last
    point's state alone (weights 0, ..., 0, 1) where t lies more than `MAX_PATH_STEP` spacings beyond the
    last point (a jump) or a spacing is not positive."""
    k = ts.shape[0]
    used = jnp.arange(k) >= k - jnp.clip(count, 1, k)
    dt = ts[:, None] - ts[None, :]
    pair = used[:, None] & used[None, :] & ~jnp.eye(k, dtype=bool)
    ratio = jnp.where(pair, (t - ts[None, :]) / jnp.where(pair, dt, 1.0), 1.0)
    weights = jnp.where(used, jnp.prod(ratio, axis=1), 0.0)
    h = ts[-1] - ts[-2]
    spaced = jnp.all(jnp.where(used[1:] & used[:-1], ts[1:] > ts[:-1], True))
    near = spaced & (t >= ts[-1]) & ((count < 2) | (t - ts[-1] <= MAX_PATH_STEP * h))
    return jnp.where(near, weights, jnp.zeros(k).at[-1].set(1.0))


@functools.lru_cache(maxsize=32)
def _sharded(fun, devices, ordered=False):
    if len(devices) > 1 and all(d.platform == "cpu" for d in devices):
        threads = _intra_op_threads()
        if threads is not None and threads <= len(devices):
            warnings.warn(f"{len(devices)} host devices share an intra-op pool of {threads} threads, on which "
                          "concurrent batched LAPACK calls can deadlock: running on one device. Call "
                          f"host_devices({len(devices)}) of morphjax.sweep (or set NPROC={host_threads(len(devices))}) "
                          "before JAX creates its CPU client.", RuntimeWarning, stacklevel=3)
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
    point after point, each warm-started from the converged states before it (`ordered_points`; fun must
    be a `case_function`), with the same answers as cold solves (to the solver's tolerance: the shares, and
    so the warm starts, depend on the device and process count) and fewer Newton iterations.

    chunk_size: points per batch (default: all at once); each chunk runs as one sharded, vmapped batch,
    padded with copies of its last point to a multiple of the device count (all processes' devices). With
    several processes (`initialize`), every process calls sweep with the same points and chunk size, solves
    the shares of the chunks it takes from the sweep's queue (each chunk one share per process) on `devices`
    (default: its own) and returns the whole result. progress: a tqdm bar over the chunks (process 0's).
    checkpoint: a .npz path (process 0's); finished chunks are saved there after each chunk, and a sweep
    restarted with the same points and chunk size continues where it stopped.
    Raises ProcessLost when another process of the sweep is lost.
    """
    from tqdm.auto import tqdm

    processes, me = jax.process_count(), jax.process_index()
    devices = list(devices if devices is not None else jax.local_devices())
    leaves, treedef = jax.tree_util.tree_flatten(points)
    leaves = [np.asarray(a) for a in leaves]
    n = leaves[0].shape[0]
    chunk_size = min(chunk_size or n, n)
    starts = list(range(0, n, chunk_size))
    shapes = jax.eval_shape(fun, treedef.unflatten([a[0] for a in leaves]))
    leaf_shapes, out_tree = jax.tree_util.tree_flatten(shapes)
    key = _fingerprint(leaves, chunk_size)
    if processes > 1:
        same_sweep(key, len(devices))
    done = _load(checkpoint, key) if checkpoint and me == 0 else {}
    if processes > 1:
        done = broadcast_done(done, starts, n, leaf_shapes)
    if done and progress and me == 0:
        resumed = sum(len(done[s][0]) for s in done)
        print(f"sweep: {resumed} of {n} points from the checkpoint {checkpoint}", file=sys.stderr)
    batch = sharded(fun, devices, ordered)
    width = len(devices) * processes

    def share_of(start):
        """(stop, points per share) of the chunk at start: `processes` shares of a multiple of the devices."""
        stop = min(start + chunk_size, n)
        return stop, (stop - start + width - 1) // width * len(devices)

    def solve_share(start, i):
        """The outputs (leaves) of share i of the chunk at start, solved on this process's devices."""
        stop, share = share_of(start)
        pad = share * processes - (stop - start)
        chunk = [np.concatenate([a[start:stop], np.repeat(a[stop - 1:stop], pad, axis=0)]) for a in leaves]
        mine = [a[i * share:(i + 1) * share] for a in chunk]
        return [np.asarray(a) for a in jax.tree_util.tree_leaves(batch(treedef.unflatten(mine)))]

    def like(start):
        """Zero arrays shaped like a share's outputs (what `_unpack` reads)."""
        share = share_of(start)[1]
        return [np.zeros((share, *a.shape), a.dtype) for a in leaf_shapes]

    pending = [s for s in starts if s not in done]
    with tqdm(total=len(starts), initial=len(starts) - len(pending), disable=not progress or me != 0, desc="sweep",
              unit="chunk") as bar:
        def finish(start, shares):
            """The chunk at start from its shares' outputs: kept, saved to the checkpoint, counted."""
            stop = share_of(start)[0]
            done[start] = [np.concatenate([o[k] for o in shares])[:stop - start] for k in range(len(leaf_shapes))]
            if checkpoint and me == 0:
                _save(checkpoint, key, done)
            bar.update()

        if processes == 1:
            for start in pending:
                finish(start, [solve_share(start, 0)])
        else:
            work_queue(f"{key}/{next(_SWEEPS)}", pending, processes, solve_share, like, finish)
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
