"""Sweep benchmark (issue 17): 256 flight points of the HALE wing (16 elements, speed 15-30 m/s and alpha 1-3
deg at random), `morphjax.sweep` in chunks of 32 points with 1 process (as the library starts, with one thread
for XLA:CPU's pool and OpenBLAS as the `morphjax` command runs, `compiler.one_thread`, and pinned to one core,
`taskset`), with 2 processes (`jax.distributed` on localhost, one device each; as a user starts them, so
`initialize` gives each its share of the cores, and with `pin=False`), and with 2 forced host devices in one
process (`sweep.host_devices(2)`), and, for the machine's own ceiling, 2 independent processes (each a 1-process
sweep of half the points pinned to its core, no jax.distributed: the pair's time is the slower one's); beside
them a Python loop of single solves of the same points, in the
1-process run. Every configuration runs in fresh processes: the first sweep compiles, then REPEATS more are
timed and the fastest is the run time (compile time = first - run). A sweep of 256 points takes a second or
two, and this machine's speed drifts by up to 2x within minutes (single runs of 2026-12-21 gave 1.82x, 1.43x,
1.29x): so the configurations run in ROUNDS, one after another in each round, and a ratio is the median of its
rounds' ratios; the first round compiles cold (no persistent cache), the later ones read the programs from a
cache of their own, so that they cost seconds. Points per second, the per-point cost against the loop's, the
outputs of all against each other, the machine and its load average before and after each configuration.
Aim (issue 17): 2 processes at least 1.7x one. Writes sweep.json and sweep.md to benchmarks/results (or -o DIR).
Run: .venv/bin/python benchmarks/bench_sweep.py [--points N] [--rounds R] [-o DIR]  (--points 8 --rounds 2 -o
/tmp/s: a check)
"""

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

OUT = Path(__file__).parent / "results"
CHUNK = 32
REPEATS = 5  # timed runs of each sweep (and of the loop) after the first; the fastest counts
ROUNDS = 4  # every configuration once per round; the first compiles cold
INPUTS = ["flight.speed", "flight.alpha"]
OUTPUTS = ["aero.CL", "aero.CD", "root.bending_moment", "tip.displacement.2"]
CONFIGS = {"1 process": dict(processes=1, devices=1),
           "1 process, one thread": dict(processes=1, devices=1, one_thread=True),
           "1 process, pinned": dict(processes=1, devices=1, pinned=True),
           "2 processes": dict(processes=2, devices=1),
           "2 processes, pin=False": dict(processes=2, devices=1, unpinned=True),
           "2 host devices": dict(processes=1, devices=2),
           "2 independent processes": dict(processes=2, devices=1, independent=True)}


def points(n):
    rng = np.random.default_rng(17)
    return np.stack([rng.uniform(15.0, 30.0, n), rng.uniform(1.0, 3.0, n)], axis=1)


def worker(config, n, save, coordinator=None, process_id=0, cache=None, loop=False):
    """One process of a configuration: its timings (JSON on stdout, process 0) and outputs (`save`, .npz);
    cache: a persistent compilation cache folder (none: compile cold); loop: time the loop of single solves."""
    from morphjax import compiler
    from morphjax.sweep import host_devices, initialize, sweep  # (morphjax.sweep is also the function)

    independent = CONFIGS[config].get("independent")  # its share of the points alone: no jax.distributed, no gather
    if CONFIGS[config].get("one_thread"):
        compiler.one_thread()
    if CONFIGS[config]["devices"] > 1:
        host_devices(CONFIGS[config]["devices"])
    if CONFIGS[config]["processes"] > 1 and not independent:
        initialize(coordinator, CONFIGS[config]["processes"], process_id, timeout=300,
                   pin=not CONFIGS[config].get("unpinned"))
    import jax

    import morphjax  # noqa: F401  (float64)
    from morphjax import cache as compilation_cache
    from morphjax.sensitivity import case_function
    from morphjax.studies import hale

    if cache:
        compilation_cache.enable(cache)
    f = case_function(hale.case(alpha=2.0), INPUTS, OUTPUTS, with_status=True)
    x = points(n)
    if independent:
        x = np.array_split(x, CONFIGS[config]["processes"])[process_id]
    t0 = time.perf_counter()
    sweep(f, x, chunk_size=CHUNK, progress=False)
    first = time.perf_counter() - t0
    runs = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        y, status = sweep(f, x, chunk_size=CHUNK, progress=False)
        runs.append(time.perf_counter() - t0)
    run = min(runs)
    row = {"config": config, **CONFIGS[config], "points": n, "chunk": CHUNK, "compile_s": first - run, "run_s": run,
           "runs_s": runs, "points_per_s": n / run, "per_point_ms": 1e3 * run / n, "devices_seen": jax.device_count(),
           "converged": int(np.sum(status.converged)), "newton_iterations": int(np.sum(status.iterations))}
    if loop:  # the loop of single solves of the same points
        t0 = time.perf_counter()
        jax.block_until_ready(f(x[0]))
        first = time.perf_counter() - t0
        loops = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            for p in x:
                jax.block_until_ready(f(p))
            loops.append(time.perf_counter() - t0)
        loop = min(loops)
        row |= {"loop_compile_s": first - loop / n, "loop_run_s": loop, "loop_runs_s": loops,
                "loop_per_point_ms": 1e3 * loop / n}
    if process_id == 0 or independent:
        np.savez(f"{save}.{process_id}.npz" if independent else save, y=y, converged=status.converged)
        print(json.dumps(row))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(config, n, folder, cache=None, loop=False):
    """Run a configuration in fresh processes: its row, with the load average before and after."""
    save = Path(folder) / f"{config.replace(' ', '_')}.npz"
    command = [sys.executable, __file__, "--worker", config, "--points", str(n), "--save", str(save)]
    command += (["--cache", str(cache)] if cache else []) + (["--loop"] if loop else [])
    before = os.getloadavg()
    independent = CONFIGS[config].get("independent")
    pin = (lambda i: ["taskset", "-c", str(i % os.cpu_count())]) if CONFIGS[config].get("pinned") or independent \
        else lambda i: []
    if CONFIGS[config]["processes"] == 1:
        children = [subprocess.Popen(pin(0) + command, stdout=subprocess.PIPE, text=True)]
    elif independent:
        children = [subprocess.Popen(pin(i) + command + ["--process-id", str(i)], stdout=subprocess.PIPE, text=True)
                    for i in range(CONFIGS[config]["processes"])]
    else:
        address = f"localhost:{free_port()}"
        children = [subprocess.Popen(pin(i) + command + ["--coordinator", address, "--process-id", str(i)],
                                     stdout=subprocess.PIPE, text=True) for i in range(CONFIGS[config]["processes"])]
    outputs = [c.communicate(timeout=3600)[0] for c in children]
    if any(c.returncode for c in children):
        raise RuntimeError(f"{config}: exit statuses {[c.returncode for c in children]}")
    # the last line of process 0's output is its row (JAX may print before it); each independent process has one
    rows = [json.loads(out.strip().splitlines()[-1]) for out in (outputs if independent else outputs[:1])]
    row = rows[0]
    if independent:  # the pair's time is the slower one's; their outputs in point order
        parts = [np.load(f"{save}.{i}.npz") for i in range(len(rows))]
        np.savez(save, **{k: np.concatenate([p[k] for p in parts]) for k in ("y", "converged")})
        row |= {"compile_s": max(r["compile_s"] for r in rows), "run_s": max(r["run_s"] for r in rows),
                "runs_s": [max(t) for t in zip(*(r["runs_s"] for r in rows))], "points": n,
                "converged": sum(r["converged"] for r in rows),
                "newton_iterations": sum(r["newton_iterations"] for r in rows)}
    return row | {"load_before": list(before), "load_after": list(os.getloadavg())}, save


def main(n, out, n_rounds=ROUNDS):
    import harness

    start_load = list(os.getloadavg())
    with tempfile.TemporaryDirectory() as folder:
        cache = Path(folder) / "cache"
        rounds, saved = [], {}  # rounds[k][config]: that round's row; saved[config]: round 1's outputs
        for k in range(n_rounds):
            rounds.append({})
            (Path(folder) / str(k)).mkdir()
            for config in CONFIGS:
                rounds[k][config], save = measure(config, n, Path(folder) / str(k), cache if k else None,
                                                  loop=k == 0 and config == "1 process")
                saved.setdefault(config, save)
                print(f"round {k + 1} of {n_rounds}, {config}: {rounds[k][config]['run_s']:.2f} s", file=sys.stderr)
        rows = [dict(rounds[0][config]) for config in CONFIGS]  # the first (cold) round's rows, and its outputs
        ref = np.load(saved["1 process"])
        for row in rows:
            other = np.load(saved[row["config"]])
            ok = ref["converged"] & other["converged"]
            row["same_status"] = bool(np.array_equal(ref["converged"], other["converged"]))
            row["max_relative_difference"] = float(np.max(np.abs(other["y"][ok] - ref["y"][ok]) /
                                                          np.maximum(np.abs(ref["y"][ok]), 1e-300), initial=0.0))
    loop = rows[0]["loop_per_point_ms"]
    for row in rows:
        runs = [r[row["config"]]["run_s"] for r in rounds]
        row["round_run_s"] = runs
        row["run_s"] = float(np.median(runs))
        row["points_per_s"] = n / row["run_s"]
        row["per_point_ms"] = 1e3 * row["run_s"] / n
        row["per_point_over_loop"] = row["per_point_ms"] / loop
        row["speedup"] = float(np.median([r["1 process"]["run_s"] / r[row["config"]]["run_s"] for r in rounds]))
    ratio = {single: [r[single]["run_s"] / r["2 processes"]["run_s"] for r in rounds]
             for single in ("1 process", "1 process, one thread", "1 process, pinned")}
    pair = [r["1 process, pinned"]["run_s"] / r["2 independent processes"]["run_s"] for r in rounds]
    report = {"benchmark": f"HALE wing (16 elements), {n} flight points (speed 15-30 m/s, alpha 1-3 deg), chunks of "
                           f"{CHUNK}", "machine": harness.describe(harness.machine()), "rounds": n_rounds,
              "load_average_before": start_load, "load_average_after": list(os.getloadavg()), "outputs": OUTPUTS,
              "rows": rows, "two_processes_over": {k: {"rounds": v, "median": float(np.median(v))}
                                                   for k, v in ratio.items()},
              "independent_pair_over_pinned": {"rounds": pair, "median": float(np.median(pair))}}
    lines = [f"# Sweep benchmark: {report['benchmark']}\n", f"Machine: {report['machine']}; load average (1, 5, 15 "
             f"min) {fmt(start_load)} before, {fmt(report['load_average_after'])} after.\n",
             f"Loop of single solves (1 process, 1 device, round 1): {loop:.2f} ms per point, compile "
             f"{rows[0]['loop_compile_s']:.1f} s.\n",
             f"{n_rounds} rounds, every configuration once per round in fresh processes; in each the run time is the "
             f"fastest of {REPEATS} sweeps after the first (which compiles: cold in round 1, from a persistent "
             "cache after). Run time and speed-up: medians over the rounds; compile: round 1.\n",
             "| configuration | processes x devices | compile (s) | run (s), median | run (s) per round | points/s | "
             "per point (ms) | per point / loop | speed-up over 1 process | converged | same as 1 process (rel.) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['config']} | {r['processes']} x {r['devices']} | {r['compile_s']:.1f} | {r['run_s']:.2f} | "
              f"{', '.join(f'{v:.2f}' for v in r['round_run_s'])} | {r['points_per_s']:.1f} | "
              f"{r['per_point_ms']:.2f} | "
              f"{r['per_point_over_loop']:.2f} | {r['speedup']:.2f} | {r['converged']} of {r['points']} | "
              f"{'yes' if r['same_status'] else 'NO'}, {r['max_relative_difference']:.1e} |" for r in rows]
    over = report["two_processes_over"]
    lines.append(f"\nAim (issue 17): 2 processes at least 1.7x one. Measured (median of the rounds' ratios): 2 "
                 f"processes (each kept to its core by `initialize`) {over['1 process']['median']:.2f}x one process "
                 f"as the library starts, {over['1 process, one thread']['median']:.2f}x one process with one thread "
                 f"(as the `morphjax` command runs) and {over['1 process, pinned']['median']:.2f}x one process "
                 "pinned to one core; per round: " + "; ".join(
                     f"{k} {', '.join(f'{v:.2f}' for v in over[k]['rounds'])}" for k in over) + ". "
                 f"Two independent processes (each half the points, pinned to its core, no jax.distributed): "
                 f"{np.median(pair):.2f}x one process pinned to one core (per round "
                 f"{', '.join(f'{v:.2f}' for v in pair)}), what this machine gives two processes that do not "
                 "wait for each other.")
    harness.write("sweep", report, lines, out)


def fmt(load):
    return ", ".join(f"{v:.2f}" for v in load)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=256)
    parser.add_argument("-o", "--output", type=Path, default=OUT)
    parser.add_argument("--rounds", type=int, default=ROUNDS)
    parser.add_argument("--worker", choices=list(CONFIGS), help=argparse.SUPPRESS)
    parser.add_argument("--save", help=argparse.SUPPRESS)
    parser.add_argument("--coordinator", help=argparse.SUPPRESS)
    parser.add_argument("--process-id", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--cache", help=argparse.SUPPRESS)
    parser.add_argument("--loop", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker, args.points, args.save, args.coordinator, args.process_id, args.cache, args.loop)
    else:
        main(args.points, args.output, args.rounds)
