"""Winglet-study benchmark (issue 14): the whole ATR 42 study (`morphjax winglet`, full and --quick, each in
a fresh process without a compilation cache, compilation included; --quick three times, its median, since this
machine's speed drifts by up to 2x within minutes) and the per-point morphing
optimisations from the straight winglet, one after another (host-loop GCMMA) against all at once (one
`jax.vmap` of `minimize_jax`). Writes benchmarks/results/winglet.json and .md.
Each run records the load before and after it (`harness.Load`). --quick: only the --quick study and the
--quick mission's optimisations, once each (a check that it runs).
Run: .venv/bin/python benchmarks/bench_winglet.py [--skip-full] [--quick] [--out DIR]
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import harness
import morphjax  # noqa: F401
from morphjax import design
from morphjax.studies import atr42, winglet

ROOT = Path(__file__).parent.parent


QUICK_RUNS = 3  # --quick studies timed; the median is the benchmark's


def timed_study(quick, runs=1):
    """Wall times (s) of `morphjax winglet` run `runs` times, each in a fresh process without a compilation
    cache (a user's first run), their median and the load of each."""
    rounds = [_study(quick) for _ in range(runs)]
    return {"wall_s": statistics.median(r["wall_s"] for r in rounds), "runs": rounds,
            "relative_energy": rounds[0]["relative_energy"]}


def _study(quick):
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "MORPHJAX_CACHE": "off"}
        cmd = [sys.executable, "-m", "morphjax.cli", "winglet", "-o", os.path.join(tmp, "out")]
        cmd += ["--quick"] if quick else []
        with harness.Load() as load:
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
        results = json.loads(Path(tmp, "out", "results.json").read_text())
    return {"wall_s": wall, "load": load.record(),
            "relative_energy": {k: c["relative_energy"] for k, c in results["cases"].items()}}


def independent(quick=True, rounds=1):
    """Per-point morphing optimisations from the straight winglet: loop and batched, each run once first
    (compilation: the same problems and iteration limit, since minimize_jax is compiled per maxiter and batch
    size), then timed in alternating rounds."""
    points = range(len(atr42.mission(quick)))
    original = winglet.original_wing(list(points), quick)
    allow = (1 + atr42.RBM_INCREASE) * max(original["rbm"])
    problems = [winglet._problem([k], quick, [1.0], allow) for k in points]
    run = {route: lambda batched=(route == "batched"): design.solve_independent(
        problems, batched=batched, tol=winglet.TOL, maxiter=winglet.MAXITER) for route in ("loop", "batched")}
    results = {}
    with harness.Load() as load:
        timings = harness.time_rounds(run, rounds, outputs=results)
    return {route: harness.strip_times(timings[route]) | {"objective": [r.fun for r in results[route]],
                                                          "nit": [r.nit for r in results[route]]}
            for route in run} | {"load": load.record()}


def main():
    args = harness.options(__doc__, **{"--skip-full": "leave out the full study"})
    with harness.Load() as load:
        report = {"machine": harness.machine(), "independent_quick": independent(True, 1 if args.quick else 3)}
        report["quick"] = timed_study(True, 1 if args.quick else QUICK_RUNS)
        if not (args.skip_full or args.quick):
            report["full"] = timed_study(False)
    report["load"] = load.record()
    ind = report["independent_quick"]
    lines = harness.header("Winglet study benchmark", report)
    lines += ["| run | wall (s), compilation included (median of the runs) | each run (s) | load before / after each "
              "(1 min) |", "|---|---|---|---|"]
    for name in ("quick", "full"):
        if name in report:
            r = report[name]
            lines.append(f"| `morphjax winglet{' --quick' if name == 'quick' else ''}` | {r['wall_s']:.0f} | "
                         + ", ".join(f"{run['wall_s']:.0f}" for run in r["runs"]) + " | "
                         + ", ".join(f"{run['load']['before'][0]:.2f} / {run['load']['after'][0]:.2f}"
                                     for run in r["runs"]) + " |")
    lines += ["", f"Per-point morphing optimisations of the --quick mission ({len(ind['loop']['nit'])} points, "
              f"from the straight winglet, compiled first; {harness.load_line(ind['load'])}):", "",
              "| route | compile (s) | best (s) | outer iterations |", "|---|---|---|---|"]
    for name in ("loop", "batched"):
        r = ind[name]
        lines.append(f"| {name} | {r['compile_s']:.1f} | {r['best_s']:.1f} | {r['nit']} |")
    harness.write("winglet", report, lines, args.out)


if __name__ == "__main__":
    main()
