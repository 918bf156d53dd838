"""Winglet-study benchmark (issue 14): the whole ATR 42 study (`morphjax winglet`, full and --quick, each in
a fresh process without a compilation cache, compilation included) and the per-point morphing
optimisations from the straight winglet, one after another (host-loop GCMMA) against all at once (one
`jax.vmap` of `minimize_jax`). Writes benchmarks/results/winglet.json and .md.
Run: .venv/bin/python benchmarks/bench_winglet.py [--skip-full]
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import morphjax  # noqa: F401
from morphjax import design
from morphjax.studies import atr42, winglet

sys.path.insert(0, str(Path(__file__).parent))
from bench_beam import machine  # noqa: E402

OUT = Path(__file__).parent / "results"
ROOT = Path(__file__).parent.parent


def timed_study(quick):
    """Wall time (s) of `morphjax winglet` in a fresh process without a compilation cache, and its load."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {k: v for k, v in os.environ.items() if k != "MORPHJAX_CACHE"}
        cmd = [sys.executable, "-m", "morphjax.cli", "winglet", "-o", os.path.join(tmp, "out")]
        cmd += ["--quick"] if quick else []
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        results = json.loads(Path(tmp, "out", "results.json").read_text())
    return {"wall_s": wall, "load_before": load, "load_after": os.getloadavg()[0],
            "relative_energy": {k: c["relative_energy"] for k, c in results["cases"].items()}}


def independent(quick=True):
    """Per-point morphing optimisations from the straight winglet: loop and batched, each compiled first."""
    points = range(len(atr42.mission(quick)))
    original = winglet.original_wing(list(points), quick)
    allow = (1 + atr42.RBM_INCREASE) * max(original["rbm"])
    problems = [winglet._problem([k], quick, [1.0], allow) for k in points]
    out = {}
    for batched in (False, True):
        # compile: the same problems and iteration limit (minimize_jax is compiled per maxiter and batch size)
        design.solve_independent(problems, batched=batched, tol=winglet.TOL, maxiter=winglet.MAXITER)
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = design.solve_independent(problems, batched=batched, tol=winglet.TOL, maxiter=winglet.MAXITER)
        out["batched" if batched else "loop"] = {
            "s": time.perf_counter() - t0, "load_before": load, "load_after": os.getloadavg()[0],
            "objective": [r.fun for r in res], "nit": [r.nit for r in res]}
    return out


def main():
    report = {"machine": machine(), "independent_quick": independent(True)}
    report["quick"] = timed_study(True)
    if "--skip-full" not in sys.argv:
        report["full"] = timed_study(False)
    OUT.mkdir(exist_ok=True)
    (OUT / "winglet.json").write_text(json.dumps(report, indent=1))
    ind = report["independent_quick"]
    lines = [f"# Winglet study benchmark\n\nMachine: {report['machine']}\n",
             "| run | wall (s), compilation included | load before / after |", "|---|---|---|"]
    for name in ("quick", "full"):
        if name in report:
            r = report[name]
            lines.append(f"| `morphjax winglet{' --quick' if name == 'quick' else ''}` | {r['wall_s']:.0f} | "
                         f"{r['load_before']:.2f} / {r['load_after']:.2f} |")
    lines += ["", f"Per-point morphing optimisations of the --quick mission ({len(ind['loop']['nit'])} points, "
              "from the straight winglet, compiled first):", "",
              "| route | time (s) | outer iterations | load before / after |", "|---|---|---|---|"]
    for name in ("loop", "batched"):
        r = ind[name]
        lines.append(f"| {name} | {r['s']:.1f} | {r['nit']} | {r['load_before']:.2f} / {r['load_after']:.2f} |")
    (OUT / "winglet.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
