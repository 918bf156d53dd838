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
`jax.distributed` (gloo collectives on CPU, jaxlib's default) before anything else uses JAX; `sweep` then
splits every chunk into contiguous equal shares, one per process, each solved on that process's own devices
as in one process, and gathers the shares (`process_allgather` of their bytes: one collective per chunk).
No program spans processes, so a process computes exactly what a single process would, and the only
cross-process step is the gather, where a dead process shows up as an error (`ProcessLost`) or, where the
connection was never made, as jax.distributed's heartbeat timeout ending the others. Process 0 alone reads
and writes the checkpoint (one file, the same format as one process's: the chunks are the same whatever the
process count, so a sweep interrupted with N processes resumes with any number) and broadcasts the finished
chunks it holds; every process returns the whole result.
"""

import functools
import hashlib
import os
import re
import sys
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from morphjax.case import CaseError
from morphjax.io import write_npz

__all__ = ["ProcessLost", "host_devices", "host_threads", "initialize", "local_cores", "ordered_points",
           "requested_host_devices", "sharded", "sweep"]

AXIS = "points"


class ProcessLost(RuntimeError):
    """A multi-process sweep lost one of its processes (it died, or never connected)."""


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


def initialize(coordinator, num_processes, process_id, timeout=300, pin=True):
    """Join a sweep of `num_processes` processes (`jax.distributed.initialize`; process 0 runs the coordinator
    service on `coordinator`, "HOST:PORT", which every process must reach). Call it before anything starts
    JAX's backend. timeout (s): how long to wait for all processes to connect, how long a silent process (no
    heartbeat) is given before it is declared dead (which ends the others), and how long the exit waits for
    the others. pin: keep this process to its share of the cores (`local_cores`) where all the processes run
    on this machine; several unpinned processes' XLA:CPU thread pools contend for the same cores
    (benchmarks/results/sweep.md: 2 processes on 2 cores 0.37x one process unpinned, 2.9x pinned). Raises
    CaseError for a malformed address or id, ProcessLost when the processes do not all connect in time
    (jaxlib 0.10 mostly aborts the process itself then: "the JAX distributed service detected fatal errors",
    status 134)."""
    host, sep, port = str(coordinator).rpartition(":")
    if not sep or not host or not port.isdigit():
        raise CaseError(f"coordinator {coordinator!r}: write HOST:PORT")
    if num_processes < 1 or not 0 <= process_id < num_processes:
        raise CaseError(f"process id {process_id} of {num_processes} processes: give 0 <= id < processes")
    if pin and hasattr(os, "sched_setaffinity"):  # Linux
        cores = local_cores(host, num_processes, process_id, sorted(os.sched_getaffinity(0)), os.cpu_count())
        if cores:
            os.sched_setaffinity(0, cores)  # before the backend starts its threads, which inherit it
    try:
        jax.distributed.initialize(coordinator, num_processes, process_id, cluster_detection_method="deactivate",
                                   initialization_timeout=int(timeout), heartbeat_timeout_seconds=int(timeout),
                                   shutdown_timeout_seconds=int(timeout))
    except jax.errors.JaxRuntimeError as exc:
        raise ProcessLost(f"process {process_id} of {num_processes}: not all processes connected to the "
                          f"coordinator {coordinator} within {timeout:g} s ({str(exc).splitlines()[0]})") from None


def local_cores(host, num_processes, process_id, available, cpu_count):
    """The cores a process of a sweep keeps (`initialize`): where the coordinator's host is a loopback
    address (every process is then on this machine) and nobody has restricted the process already (its
    `available` cores are all `cpu_count`), process i of n gets the i-th of n equal contiguous shares of
    them; None otherwise (other machines, a launcher's binding such as `srun --cpu-bind`, or fewer cores
    than processes)."""
    loopback = host in ("localhost", "::1", "[::1]") or host.startswith("127.")
    share = len(available) // num_processes
    if num_processes < 2 or not loopback or len(available) < cpu_count or share < 1:
        return None
    return available[process_id * share:(process_id + 1) * share]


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
    ordered, one point after the other, each from its predecessor's state (`ordered_points`). The batch size
    must be a multiple of the number of devices (`sweep` pads it). Cached: the same fun and devices give the
    same compiled function."""
    return _sharded(fun, tuple(devices if devices is not None else jax.local_devices()), ordered)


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
    point after point, each warm-started from its predecessor's converged state (`ordered_points`; fun must
    be a `case_function`), with the same answers as cold solves (to the solver's tolerance: the shares, and
    so the warm starts, depend on the device and process count) and fewer Newton iterations.

    chunk_size: points per batch (default: all at once); each chunk runs as one sharded, vmapped batch,
    padded with copies of its last point to a multiple of the device count (all processes' devices). With
    several processes (`initialize`), every process calls sweep with the same points and chunk size, solves
    its share of each chunk on `devices` (default: its own) and returns the whole result. progress: a tqdm
    bar over the chunks (process 0's). checkpoint: a .npz path (process 0's); finished chunks are saved there
    after each chunk, and a sweep restarted with the same points and chunk size continues where it stopped.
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
    out_tree = jax.tree_util.tree_structure(shapes)
    key = _fingerprint(leaves, chunk_size)
    if processes > 1:
        _same_sweep(key, len(devices))
    done = _load(checkpoint, key) if checkpoint and me == 0 else {}
    if processes > 1:
        done = _broadcast_done(done, starts, n, jax.tree_util.tree_leaves(shapes))
    if done and progress and me == 0:
        resumed = sum(len(done[s][0]) for s in done)
        print(f"sweep: {resumed} of {n} points from the checkpoint {checkpoint}", file=sys.stderr)
    batch = sharded(fun, devices, ordered)
    width = len(devices) * processes
    for start in tqdm(starts, disable=not progress or me != 0, desc="sweep", unit="chunk"):
        if start in done:
            continue
        stop = min(start + chunk_size, n)
        share = (stop - start + width - 1) // width * len(devices)  # points per process, a multiple of its devices
        pad = share * processes - (stop - start)
        chunk = [np.concatenate([a[start:stop], np.repeat(a[stop - 1:stop], pad, axis=0)]) for a in leaves]
        mine = [a[me * share:(me + 1) * share] for a in chunk]
        out = [np.asarray(a) for a in jax.tree_util.tree_leaves(batch(treedef.unflatten(mine)))]
        if processes > 1:
            out = _allgather(out, f"the chunk of points {start} to {stop - 1}")
        done[start] = [a[:stop - start] for a in out]
        if checkpoint and me == 0:
            _save(checkpoint, key, done)
    stacked = [np.concatenate([done[s][i] for s in starts]) for i in range(out_tree.num_leaves)]
    return out_tree.unflatten(stacked)


def _pack(arrays):
    return np.concatenate([np.ascontiguousarray(a).reshape(-1).view(np.uint8) for a in arrays] or
                          [np.zeros(0, np.uint8)])


def _unpack(data, like):
    """Arrays shaped and typed as `like`, from their packed bytes."""
    out, offset = [], 0
    for a in like:
        out.append(data[offset:offset + a.nbytes].copy().view(a.dtype).reshape(a.shape))
        offset += a.nbytes
    return out


def _collective(what, step):
    """step() (a jax.distributed collective); a failure (another process died) raised as ProcessLost."""
    try:
        return step()
    except jax.errors.JaxRuntimeError as exc:
        raise ProcessLost(f"process {jax.process_index()} of {jax.process_count()}: lost another process "
                          f"during {what} (did one die? see its output): {str(exc).splitlines()[0]}") from None


def _allgather(arrays, what):
    """Every process's `arrays` (same shapes everywhere), concatenated along their first axis in process
    order: one all-gather of their bytes."""
    from jax.experimental.multihost_utils import process_allgather

    every = _collective(what, lambda: process_allgather(_pack(arrays)))
    parts = [_unpack(row, arrays) for row in every]
    return [np.concatenate([p[i] for p in parts]) for i in range(len(arrays))]


def _same_sweep(key, devices):
    """Refuse a multi-process sweep whose processes were given other points, chunk sizes or device counts."""
    from jax.experimental.multihost_utils import process_allgather

    mine = np.frombuffer(bytes.fromhex(key) + int(devices).to_bytes(4, "little"), np.uint8)
    every = _collective("the start of the sweep", lambda: process_allgather(mine))
    other = [i for i, k in enumerate(every) if not np.array_equal(k, mine)]
    if other:
        raise CaseError(f"process {jax.process_index()}: processes {other} sweep other points, chunk sizes or "
                        "device counts than this one: give every process the same case, --vary, --chunk and devices")


def _broadcast_done(done, starts, n, shapes):
    """Process 0's finished chunks {start: [leaves]}, on every process (one broadcast of which chunks, one of
    their outputs)."""
    from jax.experimental.multihost_utils import broadcast_one_to_all

    flags = np.array([s in done for s in starts], np.uint8)
    flags = _collective("the start of the sweep", lambda: broadcast_one_to_all(flags))
    ends = [*starts[1:], n]
    chunks = [(s, e) for s, e, f in zip(starts, ends, flags) if f]
    if not chunks:
        return {}
    like = [np.zeros((e - s, *a.shape), a.dtype) for s, e in chunks for a in shapes]
    data = _pack(done[s][i] for s, _ in chunks for i in range(len(shapes))) if jax.process_index() == 0 \
        else _pack(like)
    data = _unpack(_collective("the start of the sweep", lambda: broadcast_one_to_all(data)), like)
    return {s: data[k * len(shapes):(k + 1) * len(shapes)] for k, (s, _) in enumerate(chunks)}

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
