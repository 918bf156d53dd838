"""Static aeroelastic benchmark (issue 4): the HALE wing, 20 elements / 20 panels on the half span.

morphjax: compile time, warm untrimmed solve from the undeformed state, warm trimmed solve, Newton iterations
and continuation steps. Beside it, in the same run when the `openaerostruct` extra is installed,
OpenAeroStruct's aerostructural analysis of the same wing (linear tube beam, started from zero each time).
Writes benchmarks/results/aeroelastic.json and .md. Run: .venv/bin/python benchmarks/bench_aeroelastic.py
"""

import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import morphjax  # noqa: F401
from morphjax.api import aeroelastic_problem, solver_options
from morphjax.case import load_case
from morphjax.equilibrium import solve_aeroelastic
from morphjax.model import build_model
from morphjax.studies import hale

sys.path.insert(0, str(Path(__file__).parent))
from bench_beam import machine  # noqa: E402
import oas_reference  # noqa: E402

OUT = Path(__file__).parent / "results"
ELEMENTS = 20


def timed_solve(case, repeats):
    """(solution, compile time s, warm solve times s) of `solve_aeroelastic` for a validated case."""
    topology, config, params = aeroelastic_problem(case, build_model(case))
    options = solver_options(case)
    t0 = time.perf_counter()
    compiled = solve_aeroelastic.lower(topology, config, params, options).compile()
    compile_s = time.perf_counter() - t0
    sol = compiled(params)
    jax.block_until_ready(sol)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(params))
        times.append(time.perf_counter() - t0)
    return sol, compile_s, times


def bench(trimmed, repeats=20):
    weight = 280.0 if trimmed else 0.0  # about the untrimmed 2 deg lift, so alpha stays near 2 deg
    case = load_case(hale.case(alpha=2.0 if not trimmed else 1.0, elements=ELEMENTS, weight=weight))
    sol, compile_s, times = timed_solve(case, repeats)
    return {"case": "trimmed" if trimmed else "untrimmed, alpha 2 deg", "compile_s": compile_s,
            "warm_ms": 1e3 * float(np.median(times)), "best_ms": 1e3 * float(np.min(times)),
            "newton_iterations": int(sol.status.iterations), "continuation_steps": int(sol.status.steps),
            "converged": bool(sol.status.converged), "alpha_deg": float(np.degrees(sol.state.alpha)),
            "tip_z_m": float(sol.state.x[-1, 2]), "lift_N": float(sol.aero.lift)}


def main():
    rows = [bench(False), bench(True)]
    oas = None
    if oas_reference.available():
        oas = oas_reference.time_analysis(oas_reference.hale_problem(n_panels_half=ELEMENTS), repeats=10)
        oas = {k: oas[k] for k in ("best_s", "median_s", "coupled_iterations_last_solve", "tip_z_m", "CL")}
    report = {"benchmark": f"HALE wing, {ELEMENTS} elements / panels on the half span, 25 m/s",
              "machine": machine(), "morphjax": rows, "openaerostruct": oas}
    OUT.mkdir(exist_ok=True)
    (OUT / "aeroelastic.json").write_text(json.dumps(report, indent=1))
    lines = [f"# Static aeroelastic benchmark: {report['benchmark']}\n", f"Machine: {report['machine']}\n",
             "| code | case | compile (s) | warm median (ms) | best (ms) | Newton its | steps | tip z (m) |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| morphjax (nonlinear) | {r['case']} | {r['compile_s']:.1f} | {r['warm_ms']:.1f} | "
              f"{r['best_ms']:.1f} | "
              f"{r['newton_iterations']} | {r['continuation_steps']} | {r['tip_z_m']:.3f} |" for r in rows]
    if oas:
        lines.append(f"| OpenAeroStruct (linear tube) | untrimmed, alpha 2 deg | - | {1e3 * oas['median_s']:.1f} | "
                     f"{1e3 * oas['best_s']:.1f} | {oas['coupled_iterations_last_solve']} (NLBGS) | - | "
                     f"{oas['tip_z_m']:.3f} |")
        ratio = oas["best_s"] * 1e3 / rows[1]["best_ms"]
        lines.append(f"\nOpenAeroStruct analysis time / morphjax trimmed solve time (best of each): {ratio:.1f}x "
                     "(target: at least 10x)")
    (OUT / "aeroelastic.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
