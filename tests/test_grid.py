"""Issue 17: `morphjax sweep CASE --vary PATH=... --outputs ... -o FILE.csv`, one row per grid point."""

import csv
import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from morphjax import cli
from morphjax.api import solve_case
from morphjax.case import to_toml
from morphjax.studies import beams

BEAM = beams.tip_load_case(1.0, elements=4)


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def case_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid") / "beam.toml"
    path.write_text(to_toml(BEAM))
    return path


def test_a_grid_of_two_inputs_gives_the_single_solves(case_file, tmp_path, capsys):
    """3 x 2 points, the first --vary slowest; each row's output is the point's own solve_case (1e-10); a
    rerun from the checkpoint writes the same file."""
    out, check = tmp_path / "sweep.csv", tmp_path / "sweep.npz"
    args = ["sweep", str(case_file), "--vary", "load.0.force.2=0.5:2:3", "--vary", "segment.0.EI_flap=1,2",
            "--outputs", "tip.displacement.2", "tip.displacement.1", "-o", str(out), "--checkpoint", str(check),
            "--chunk", "4"]
    assert cli.main(args) == 0
    table = rows(out)
    assert [(float(r["load.0.force.2"]), float(r["segment.0.EI_flap"])) for r in table] == [
        (0.5, 1.0), (0.5, 2.0), (1.25, 1.0), (1.25, 2.0), (2.0, 1.0), (2.0, 2.0)]
    assert all(r["converged"] == "true" and r["message"] == "converged" for r in table)
    for k in (1, 4):
        case = BEAM | {"load": [BEAM["load"][0] | {"force": [0.0, 0.0, float(table[k]["load.0.force.2"])]}],
                       "segment": [BEAM["segment"][0] | {"EI_flap": float(table[k]["segment.0.EI_flap"])}]}
        tip = solve_case(case)["tip"]["displacement"]
        assert float(table[k]["tip.displacement.2"]) == pytest.approx(tip[2], rel=1e-10)
        assert float(table[k]["tip.displacement.1"]) == pytest.approx(tip[1], rel=1e-10)
    first = out.read_text()
    assert cli.main(args) == 0 and out.read_text() == first
    assert "6 points, 6 converged" in capsys.readouterr().out


def test_an_ordered_sweep_gives_the_unordered_rows_in_fewer_iterations(case_file, tmp_path):
    """`--ordered` along 10 tip loads: each point warm-started from an extrapolation of the points before it,
    the same outputs as the unordered sweep (1e-8) in fewer Newton iterations in all."""
    out = {}
    for flag in ([], ["--ordered"]):
        path = tmp_path / f"sweep{len(flag)}.csv"
        assert cli.main(["sweep", str(case_file), "--vary", "load.0.force.2=0.5:2:10", "--outputs",
                         "tip.displacement.2", "tip.displacement.1", "-o", str(path), *flag]) == 0
        out[bool(flag)] = rows(path)
    for cold, warm in zip(out[False], out[True]):
        assert warm["converged"] == "true"
        for name in ("tip.displacement.2", "tip.displacement.1"):
            assert float(warm[name]) == pytest.approx(float(cold[name]), rel=1e-8)
    assert sum(int(r["iterations"]) for r in out[True]) < sum(int(r["iterations"]) for r in out[False])


@pytest.mark.parametrize("vary, outputs, message", [
    ("load.0.force.2=0:1:0", "tip.displacement.2", "empty range"),
    ("load.0.force.2=0:1", "tip.displacement.2", "START:STOP:N"),
    ("load.0.force.2=a,1", "tip.displacement.2", "not a number"),
    ("load.0.force.2=nan", "tip.displacement.2", "not a finite number"),
    ("load.7.force.2=0,1", "tip.displacement.2", "load.7"),
    ("flight.speed=10,20", "tip.displacement.2", "flight"),
    ("load.0.force.2=0,1", "tip.nothing", "tip.nothing"),
])
def test_bad_grids_are_refused_before_solving(case_file, tmp_path, capsys, vary, outputs, message):
    out = tmp_path / "sweep.csv"
    assert cli.main(["sweep", str(case_file), "--vary", vary, "--outputs", outputs, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()


# several processes (jax.distributed on localhost): 8 points in chunks of 4, shares of 2 per process (one
# compilation per process: on a loaded 2-core machine each one takes minutes)
GRID = ["--vary", "load.0.force.2=0.5:2:4", "--vary", "segment.0.EI_flap=1,2", "--outputs", "tip.displacement.2",
        "tip.displacement.1", "root.bending_moment", "--chunk", "4"]
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
LOST = ("not all processes connected", "lost another process",  # morphjax's ProcessLost, exit 1
        "the JAX distributed service detected fatal errors")  # jaxlib's own abort of the survivors


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(case_file, out, i, port, log, checkpoint=None, processes=2, timeout=300):
    """Process i of a `morphjax sweep` of `processes` processes, its output (stdout and stderr) to `log`."""
    command = [sys.executable, "-m", "morphjax.cli", "sweep", str(case_file), *GRID, "-o", str(out),
               "--coordinator", f"localhost:{port}", "--num-processes", str(processes), "--process-id", str(i),
               "--timeout", str(timeout), *(["--checkpoint", str(checkpoint)] if checkpoint else [])]
    return subprocess.Popen(command, env=ENV, stdout=log.open("w"), stderr=subprocess.STDOUT)


def run_processes(case_file, tmp_path, name, checkpoint=None):
    """The sweep by 2 processes: (their exit statuses, their outputs)."""
    port, logs = free_port(), [tmp_path / f"{name}.{i}.log" for i in range(2)]
    children = [start(case_file, tmp_path / f"{name}.csv", i, port, logs[i], checkpoint) for i in range(2)]
    return [c.wait(timeout=1800) for c in children], [log.read_text() for log in logs]


@pytest.fixture(scope="module")
def two_processes(case_file, tmp_path_factory):
    """The 8-point sweep by 2 processes, with a checkpoint: (CSV path, checkpoint path)."""
    tmp = tmp_path_factory.mktemp("processes")
    codes, logs = run_processes(case_file, tmp, "two", tmp / "two.npz")
    assert codes == [0, 0], logs
    assert "8 points, 8 converged" in logs[0] and "process 1 of 2: 8 points done" in logs[1]
    return tmp / "two.csv", tmp / "two.npz"


def same_table(a, b, rtol=1e-12):
    """Two sweep CSVs: the same header, statuses and messages; the numbers to rtol."""
    assert list(a[0]) == list(b[0]) and len(a) == len(b)
    for x, y in zip(a, b):
        for name in x:
            if name in ("converged", "iterations", "steps", "message"):
                assert x[name] == y[name], name
            else:
                assert float(x[name]) == pytest.approx(float(y[name]), rel=rtol, abs=1e-300), name


def test_two_processes_give_the_single_process_sweep(case_file, two_processes, tmp_path, user_command):
    """Each process solves its shares on its own device; process 0 writes the one CSV: equal to one
    process's to 1e-12, statuses included (a `morphjax sweep` of its own, compiled as a user's like the two
    processes (`user_command`): the test process's programs compile at -O0, tests/conftest.py, and the
    residual norm of a converged point is round-off that another compilation changes)."""
    single = tmp_path / "single.csv"
    user_command("sweep", case_file, *GRID, "-o", single, timeout=1800)
    same_table(rows(two_processes[0]), rows(single))
    assert sorted(p.name for p in two_processes[0].parent.iterdir()) == [  # one CSV, one checkpoint, no leftovers
        "two.0.log", "two.1.log", "two.csv", "two.npz"]


def test_a_lost_process_is_reported_and_a_rerun_completes_only_the_missing_points(case_file, two_processes,
                                                                                     tmp_path):
    """A process that never comes, or one killed during the sweep: the other one says so and stops (exit 1
    with morphjax's message, or jaxlib's abort, status 134, when its distributed service ends it), no CSV.
    The rerun with the checkpoint of an interrupted run (chunk 4-7 missing; a marked value in chunk 0-3, to
    see that it is taken, not solved again) solves the missing chunk only."""
    out = tmp_path / "sweep.csv"
    log = tmp_path / "alone.log"
    assert start(case_file, out, 0, free_port(), log, timeout=5).wait(timeout=300) != 0 and not out.exists()
    assert any(m in log.read_text() for m in LOST), log.read_text()
    port, logs = free_port(), [tmp_path / "killed.0.log", tmp_path / "killed.1.log"]
    # --timeout 20: also how long the survivor waits for the heartbeat of the killed one
    children = [start(case_file, out, i, port, logs[i], timeout=20) for i in range(2)]
    while "sweep:" not in logs[0].read_text() and children[0].poll() is None:  # both connected, solving
        time.sleep(0.05)
    children[1].kill()
    assert children[0].wait(timeout=1800) != 0 and children[1].wait() != 0 and not out.exists()
    assert any(m in logs[0].read_text() for m in LOST), logs[0].read_text()

    with np.load(two_processes[1]) as data:  # finished chunks {start}_{leaf}: as a run stopped in chunk 4-7
        kept = {name: data[name] for name in data.files if not name.startswith("4_")}
    kept["0_0"] = kept["0_0"].copy()
    kept["0_0"][1, 0] = 12345.0  # point 1, output 0 (tip.displacement.2)
    np.savez(tmp_path / "resume.npz", **kept)
    codes, logs = run_processes(case_file, tmp_path, "resume", tmp_path / "resume.npz")
    assert codes == [0, 0], logs
    assert "sweep: 4 of 8 points from the checkpoint" in logs[0]
    table, full = rows(tmp_path / "resume.csv"), rows(two_processes[0])
    assert float(table[1]["tip.displacement.2"]) == 12345.0
    table[1]["tip.displacement.2"] = full[1]["tip.displacement.2"]
    same_table(table, full, rtol=0.0)


def test_import_leaves_the_environment_and_host_devices_opts_in():
    """`import morphjax.sweep` sets nothing, even with forced host devices asked for; `host_devices(2)` gives
    2 devices and a pool of threads to match (NPROC), and refuses once JAX's backend has started."""
    script = textwrap.dedent("""
        import os
        before = dict(os.environ)
        import morphjax.sweep
        from morphjax.sweep import host_devices
        drop = lambda env: {k: v for k, v in env.items() if k != "OPENBLAS_NUM_THREADS"}  # morphjax's, issue 12
        assert drop(os.environ) == drop(before) and "NPROC" not in os.environ
        host_devices(2)
        import jax
        assert len(jax.devices()) == 2 and int(os.environ["NPROC"]) >= 4
        try:
            host_devices(3)
        except RuntimeError as exc:
            print("refused:", exc)
    """)
    env = {**ENV, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    env.pop("NPROC", None)
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "refused: jax_num_cpu_devices config should be updated before backends are initialized" in done.stdout


PINNED = """
import json, os, sys
from morphjax.sweep import initialize
initialize(sys.argv[1], 2, int(sys.argv[2]), timeout=120, pin=sys.argv[3] == "pin")
import jax
assert len(jax.devices()) == 2
print(json.dumps(sorted(os.sched_getaffinity(0))))
"""


def test_processes_on_one_machine_keep_their_share_of_the_cores():
    """`initialize` pins each process of a sweep whose coordinator is on this machine to its share of the
    cores (unpinned, 2 processes on 2 cores ran at 0.37x one process; pinned 2.9x); other machines' and
    already bound processes are left alone. Two real processes: disjoint shares that cover the cores, and
    with pin=False both keep all of them."""
    from morphjax.sweep import local_cores

    assert local_cores("localhost", 2, 1, [0, 1, 2, 3], 4) == [2, 3]
    assert local_cores("127.0.0.1", 3, 2, list(range(7)), 7) == [4, 5]
    assert local_cores("node07", 2, 0, [0, 1], 2) is None  # processes on other machines: the launcher binds
    assert local_cores("localhost", 2, 0, [1], 2) is None  # already bound (taskset, srun --cpu-bind)
    assert local_cores("localhost", 4, 0, [0, 1], 2) is None  # fewer cores than processes
    assert local_cores("localhost", 1, 0, [0, 1], 2) is None
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2 or len(cores) < os.cpu_count():
        pytest.skip("needs two cores, unbound")
    for mode in ("pin", "no-pin"):
        port = free_port()
        children = [subprocess.Popen([sys.executable, "-c", PINNED, f"localhost:{port}", str(i), mode], env=ENV,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
        outs = [c.communicate(timeout=300) for c in children]
        assert all(c.returncode == 0 for c in children), [err for _, err in outs]
        shares = [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]
        if mode == "pin":
            assert not set(shares[0]) & set(shares[1]) and sorted(shares[0] + shares[1]) == cores, shares
        else:
            assert shares == [cores, cores]


class FakeStore:
    """jax.distributed's key-value store and barrier, for processes played by threads of this one."""

    def __init__(self, processes):
        self.data, self.changed = {}, threading.Condition()
        self.barrier = threading.Barrier(processes)

    def key_value_increment(self, key, increment):
        with self.changed:
            self.data[key] = self.data.get(key, 0) + increment
            return self.data[key]

    def key_value_set_bytes(self, key, value):
        with self.changed:
            self.data[key] = value
            self.changed.notify_all()

    def key_value_try_get_bytes(self, key):
        with self.changed:
            if key not in self.data:
                raise jax.errors.JaxRuntimeError(f"NOT_FOUND: Config key {key} not found.")
            return self.data[key]

    def blocking_key_value_get_bytes(self, key, timeout_in_ms):
        with self.changed:
            assert self.changed.wait_for(lambda: key in self.data, timeout_in_ms / 1e3)
            return self.data[key]

    def wait_at_barrier(self, name, timeout_in_ms):
        self.barrier.wait(timeout_in_ms / 1e3)

    def key_value_delete(self, prefix):
        with self.changed:
            for key in [k for k in self.data if k.startswith(prefix)]:
                del self.data[key]


def test_the_work_queue_gives_a_faster_process_more_shares():
    """`processes.work_queue` with two processes (threads here, sharing a store like jax.distributed's), one
    five times slower per share than the other: every chunk reaches both, whole and in order, the faster one
    solves more of the shares (with equal shares each would solve 12 of the 24), and the store is left empty."""
    from morphjax.processes import work_queue

    store, pending, solved = FakeStore(2), list(range(0, 48, 4)), {0: [], 1: []}
    finished = {0: [], 1: []}

    def process(me, seconds):
        def solve_share(start, i):
            time.sleep(seconds)
            solved[me].append((start, i))
            return [np.full(2, 10.0 * start + i), np.full((2, 3), float(me))]

        def like(start):
            return [np.zeros(2), np.zeros((2, 3))]

        work_queue("test", pending, 2, solve_share, like, lambda start, shares: finished[me].append((start, shares)),
                   client=store, me=me)

    threads = [threading.Thread(target=process, args=(me, seconds)) for me, seconds in ((0, 0.01), (1, 0.05))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(solved[0] + solved[1]) == [(s, i) for s in pending for i in range(2)]
    assert len(solved[0]) >= 16, solved  # about 20 of 24 at 5x the speed
    for me in (0, 1):
        assert [start for start, _ in finished[me]] == pending
        for start, shares in finished[me]:
            assert [list(s[0]) for s in shares] == [[10.0 * start + i] * 2 for i in range(2)]
            who = [0 if (start, i) in solved[0] else 1 for i in range(2)]
            assert [s[1][0, 0] for s in shares] == who
    assert store.data == {}
