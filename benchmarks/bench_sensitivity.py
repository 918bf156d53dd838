"""Sensitivity and sweep benchmark (issue 6): the HALE wing, 20 elements / 20 panels on the half span, 25 m/s.

morphjax: warm solve; warm solve + implicit gradient of 1 and of 10 outputs with respect to 3 inputs (root and
tip geometric twist, alpha), each in forward and reverse mode; per-point cost of a vmapped sweep over
flight points (speed, alpha) at batch sizes 1, 8, 32 and 128. Compile times apart. Beside it, in the same
run when the `openaerostruct` extra is installed, OpenAeroStruct's `compute_totals` of the comparable linear
problem (its 1 x 3 and 10 x 3 cases: CL, and tip displacements + CL + CD + failure + fuel burn, with respect
to its 3 twist control points), timed at the converged state (the analysis not included; morphjax's times
include the solve). Writes benchmarks/results/sensitivity.json and .md.
Run: .venv/bin/python benchmarks/bench_sensitivity.py
"""

import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import morphjax  # noqa: F401
from morphjax.sensitivity import case_function, value_and_jacobian
from morphjax.studies import hale
from morphjax.sweep import sharded

sys.path.insert(0, str(Path(__file__).parent))
from bench_beam import machine  # noqa: E402
import oas_reference  # noqa: E402

OUT = Path(__file__).parent / "results"
ELEMENTS = 20
INPUTS = ["segment.0.twist.0", "segment.0.twist.1", "flight.alpha"]
ONE = ["aero.CL"]
TEN = ["tip.displacement.0", "tip.displacement.1", "tip.displacement.2", "tip.twist", "aero.CL", "aero.CD",
       "aero.CDi", "root.bending_moment", "aero.lift", "aero.drag"]
BATCHES = (1, 8, 32, 128)


def case():
    c = hale.case(alpha=2.0, elements=ELEMENTS)
    c["segment"][0]["twist"] = [0.0, 0.0]
    return c


def timed(fun, x, repeats):
    """(compile s, best s, median s) of fun(x)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fun(x))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fun(x))
        times.append(time.perf_counter() - t0)
    return first - min(times), min(times), float(np.median(times))


def main():
    rows = []
    f1 = case_function(case(), INPUTS, ONE)
    compile_s, best, median = timed(f1, f1.x0, 30)
    solve_best = best
    rows.append({"what": "solve (untrimmed, from the undeformed state)", "compile_s": compile_s, "best_ms": 1e3 * best,
                 "median_ms": 1e3 * median})
    for outputs in (ONE, TEN):
        f = case_function(case(), INPUTS, outputs)
        for mode in ("reverse", "forward"):
            compile_s, best, median = timed(value_and_jacobian(f, mode), f.x0, 30)
            rows.append({"what": f"solve + gradient, {len(outputs)} output(s) x 3 inputs ({mode})",
                         "compile_s": compile_s, "best_ms": 1e3 * best, "median_ms": 1e3 * median,
                         "ratio_to_solve": best / solve_best})
    fs = case_function(case(), ["flight.speed", "flight.alpha"], ONE, with_status=True)
    batched = sharded(fs, jax.devices()[:1])
    sweeps = []
    rng = np.random.default_rng(0)
    for n in BATCHES:
        points = np.stack([rng.uniform(15.0, 30.0, n), rng.uniform(1.0, 3.0, n)], axis=1)
        compile_s, best, median = timed(batched, points, 5 if n >= 32 else 10)
        converged = bool(np.all(np.asarray(batched(points)[1].converged)))
        sweeps.append({"batch": n, "compile_s": compile_s, "best_ms": 1e3 * best, "per_point_ms": 1e3 * best / n,
                       "solve_over_per_point": solve_best * n / best, "all_converged": converged})
    oas = None
    if oas_reference.available():
        prob = oas_reference.hale_problem(n_panels_half=ELEMENTS)
        o = oas_reference
        oas = {"1x3": o.time_totals(prob, of=(o.CL,), wrt=(o.TWIST_CP,), repeats=15),
               "10x3": o.time_totals(prob, of=(o.TIP, o.CL, o.CD, o.FAILURE, o.FUELBURN), wrt=(o.TWIST_CP,),
                                     repeats=15)}
        oas = {k: {"best_ms": 1e3 * v["best_s"], "median_ms": 1e3 * v["median_s"], "n_of": v["n_of"],
                   "n_wrt": v["n_wrt"], "mode": v["mode"]} for k, v in oas.items()}
    report = {"benchmark": f"HALE wing, {ELEMENTS} elements / panels on the half span, 25 m/s, alpha 2 deg",
              "machine": machine(), "morphjax": rows, "sweep": sweeps, "openaerostruct_totals": oas}
    OUT.mkdir(exist_ok=True)
    (OUT / "sensitivity.json").write_text(json.dumps(report, indent=1))
    lines = [f"# Sensitivity and sweep benchmark: {report['benchmark']}\n", f"Machine: {report['machine']}\n",
             "Inputs: root and tip geometric twist, alpha. Gradients by implicit differentiation; the times "
             "include the solve.\n",
             "| what | compile (s) | best (ms) | median (ms) | best / solve |", "|---|---|---|---|---|"]
    lines += [f"| {r['what']} | {r['compile_s']:.1f} | {r['best_ms']:.1f} | {r['median_ms']:.1f} | "
              f"{r.get('ratio_to_solve', 1.0):.2f} |" for r in rows]
    lines += ["\nvmapped sweep over (speed, alpha), one device:\n",
              "| batch | compile (s) | batch time (ms) | per point (ms) | single solve / per point | all converged |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {s['batch']} | {s['compile_s']:.1f} | {s['best_ms']:.1f} | {s['per_point_ms']:.2f} | "
              f"{s['solve_over_per_point']:.2f} | {s['all_converged']} |" for s in sweeps]
    lines.append("\nTarget: per point at batch 32 at most a fifth of a single solve (ratio >= 5).")
    if oas:
        lines += ["\nOpenAeroStruct `compute_totals` at its converged state (linear tube beam, same mesh):\n",
                  "| case | best (ms) | median (ms) | mode | morphjax solve + gradient, best (ms) | OAS / morphjax |",
                  "|---|---|---|---|---|---|"]
        for key, n_out in (("1x3", 1), ("10x3", 10)):
            ours = min(r["best_ms"] for r in rows if r["what"].startswith(f"solve + gradient, {n_out} "))
            lines.append(f"| {oas[key]['n_of']} of x {oas[key]['n_wrt']} wrt | {oas[key]['best_ms']:.1f} | "
                         f"{oas[key]['median_ms']:.1f} | {oas[key]['mode']} | {ours:.1f} | "
                         f"{oas[key]['best_ms'] / ours:.1f}x |")
        lines.append("\nTarget: gradients at least 10x faster than OpenAeroStruct's.")
    (OUT / "sensitivity.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
