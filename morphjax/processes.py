"""Sweeps over several processes (`jax.distributed`): joining them, and sharing a sweep's work among them.

Several processes (one per host on a cluster, or several on one machine): `initialize` starts
`jax.distributed` (gloo collectives on CPU, jaxlib's default) before anything else uses JAX; `morphjax.sweep`
then splits every chunk into contiguous equal shares, one per process, and the processes take the shares from a
queue (`work_queue`: a counter in jax.distributed's key-value store), each solving a share on its own
devices as in one process and publishing its outputs there; a process that is faster (a quieter core, a
faster host) solves more shares instead of waiting for the slower one at every chunk. No program spans
processes, and the shares are the same whoever solves them, so the results are those of one process
solving the same shares; a dead process shows up as an error of the store (`ProcessLost`) or, where the
connection was never made, as jax.distributed's heartbeat timeout ending the others. Process 0 alone reads
and writes the checkpoint (one file, the same format as one process's: the chunks are the same whatever the
process count, so a sweep interrupted with N processes resumes with any number) and broadcasts the finished
chunks it holds; every process returns the whole result.
"""

import os

import jax
import numpy as np

from morphjax.case import CaseError

__all__ = ["ProcessLost", "broadcast_done", "collective", "initialize", "local_cores", "same_sweep", "work_queue"]


class ProcessLost(RuntimeError):
    """A multi-process sweep lost one of its processes (it died, or never connected)."""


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


def collective(what, step):
    """step() (a jax.distributed collective); a failure (another process died) raised as ProcessLost."""
    try:
        return step()
    except jax.errors.JaxRuntimeError as exc:
        raise ProcessLost(f"process {jax.process_index()} of {jax.process_count()}: lost another process "
                          f"during {what} (did one die? see its output): {str(exc).splitlines()[0]}") from None


def _client():
    """This process's jax.distributed client (its key-value store and barriers; jax's own, not public API)."""
    from jax._src import distributed

    return distributed.global_state.client


WAIT_MS = 7 * 24 * 3600 * 1000  # how long a process waits for another's share: a dead one ends the wait sooner


def work_queue(prefix, pending, processes, solve_share, like, finish, client=None, me=None):
    """The shares of the chunks at `pending` (`processes` shares each), solved by whichever process claims
    them: each process claims the next share from a counter in jax.distributed's key-value store (an atomic
    increment), solves it (solve_share(start, i) -> its output leaves) and publishes the outputs' bytes
    there, until none is left; then every process reads the shares it did not solve and hands each whole chunk
    to finish(start, shares), process 0 as soon as a chunk is complete (its checkpoint). A faster process so
    solves more shares instead of waiting for the slower one at every chunk. A dead process shows up as an
    error of the store (`ProcessLost`) or as jax.distributed's heartbeat timeout ending the others. like(start):
    zero arrays shaped like a share's outputs; client, me: the store and this process's index (default:
    jax.distributed's)."""
    client = _client() if client is None else client
    me = jax.process_index() if me is None else me
    tasks = [(start, i) for start in pending for i in range(processes)]
    have, left = {}, list(pending)  # the shares' outputs this process holds: its own and those it has read

    def name(task):
        return f"morphjax/sweep/{prefix}/{task[0]}/{task[1]}"

    def fetch(task, wait):
        """The outputs of a share: held, or read from the store (None where not there yet)."""
        if task in have:
            return have[task]
        if wait:
            data = collective(f"the chunk of points from {task[0]}",
                              lambda: client.blocking_key_value_get_bytes(name(task), WAIT_MS))
        else:
            try:
                data = client.key_value_try_get_bytes(name(task))
            except jax.errors.JaxRuntimeError as exc:
                if "NOT_FOUND" not in str(exc):
                    raise ProcessLost(f"process {me}: lost another process ({str(exc).splitlines()[0]})") from None
                return None
        have[task] = _unpack(np.frombuffer(data, np.uint8), like(task[0]))
        return have[task]

    def finish_ready(wait):
        """Hand over the chunks whose shares are all there, in order (all of them, waiting, when `wait`)."""
        while left:
            shares = [fetch((left[0], i), wait) for i in range(processes)]
            if any(s is None for s in shares):
                return
            finish(left.pop(0), shares)

    def claim():
        return collective("a claim of the next share",
                          lambda: client.key_value_increment(f"morphjax/sweep/{prefix}/next", 1)) - 1

    k = claim()
    while k < len(tasks):
        have[tasks[k]] = solve_share(*tasks[k])
        collective(f"the chunk of points from {tasks[k][0]}",
                   lambda: client.key_value_set_bytes(name(tasks[k]), _pack(have[tasks[k]]).tobytes()))
        if me == 0:
            finish_ready(wait=False)
        k = claim()
    finish_ready(wait=True)
    collective("the end of the sweep", lambda: client.wait_at_barrier(f"morphjax/sweep/{prefix}/end", WAIT_MS))
    if me == 0:
        client.key_value_delete(f"morphjax/sweep/{prefix}")


def same_sweep(key, devices):
    """Refuse a multi-process sweep whose processes were given other points, chunk sizes or device counts."""
    from jax.experimental.multihost_utils import process_allgather

    mine = np.frombuffer(bytes.fromhex(key) + int(devices).to_bytes(4, "little"), np.uint8)
    every = collective("the start of the sweep", lambda: process_allgather(mine))
    other = [i for i, k in enumerate(every) if not np.array_equal(k, mine)]
    if other:
        raise CaseError(f"process {jax.process_index()}: processes {other} sweep other points, chunk sizes or "
                        "device counts than this one: give every process the same case, --vary, --chunk and devices")


def broadcast_done(done, starts, n, shapes):
    """Process 0's finished chunks {start: [leaves]}, on every process (one broadcast of which chunks, one of
    their outputs)."""
    from jax.experimental.multihost_utils import broadcast_one_to_all

    flags = np.array([s in done for s in starts], np.uint8)
    flags = collective("the start of the sweep", lambda: broadcast_one_to_all(flags))
    ends = [*starts[1:], n]
    chunks = [(s, e) for s, e, f in zip(starts, ends, flags) if f]
    if not chunks:
        return {}
    like = [np.zeros((e - s, *a.shape), a.dtype) for s, e in chunks for a in shapes]
    data = _pack(done[s][i] for s, _ in chunks for i in range(len(shapes))) if jax.process_index() == 0 \
        else _pack(like)
    data = _unpack(collective("the start of the sweep", lambda: broadcast_one_to_all(data)), like)
    return {s: data[k * len(shapes):(k + 1) * len(shapes)] for k, (s, _) in enumerate(chunks)}
