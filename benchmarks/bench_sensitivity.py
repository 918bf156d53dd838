"""Sensitivity and sweep benchmark (issues 6 and 13): the HALE wing, 20 elements / 20 panels on the half span,
25 m/s, alpha 2 deg, from the undeformed state.

- Solve + gradient of 2 outputs (CL, CD) with respect to 6 inputs (root and tip geometric twist, alpha,
  EI_flap, GJ, chord) in reverse mode, for EA = GA_chord = GA_normal = 1e9 and 1e8 N, beside
  OpenAeroStruct's `compute_totals` of CL and CD with respect to its 6 inputs (3 twist control points, 2
  wall-thickness control points, alpha) at its converged state (its analysis not included; morphjax's
  times include the solve), its tube's E*A matched, when the `openaerostruct` extra is installed. Timed in
  one process in alternating rounds (`harness`), OpenBLAS at 1 thread; on a loaded machine the ratios are
  not published.
- An ordered, warm-started sweep of 64 speeds from 15 to 30 m/s (`morphjax.sweep(..., ordered=True)`: each
  point from an extrapolation of the converged states before it) beside a cold single solve.
- Per-point cost of a vmapped sweep over random flight points (speed 15-30 m/s, alpha 1-3 deg) at batch
  sizes 1, 8, 32 and 128, on one device and, in a second process with two forced host devices
  (`XLA_FLAGS=--xla_force_host_platform_device_count=2`), sharded on both cores; each beside a Python loop
  of single solves of the same points.

Writes benchmarks/results/sensitivity.json and .md.
Run: .venv/bin/python benchmarks/bench_sensitivity.py [--quick] [--out DIR]
"""

import json
import os
import subprocess
import sys

import jax
import numpy as np

import cases
import harness
import oas_model
import oas_timing
from morphjax import sweep
from morphjax.sensitivity import case_function, value_and_jacobian
from morphjax.lanes import lanes
from morphjax.sweep import sharded
from oas_wing import tube_for_axial

INPUTS = ["segment.0.twist.0", "segment.0.twist.1", "flight.alpha", "segment.0.EI_flap", "segment.0.GJ",
          "segment.0.chord"]
OUTPUTS = ["aero.CL", "aero.CD"]
EAS = (1e9, 1e8)
SPEEDS = np.linspace(15.0, 30.0, 64)
BATCHES = (1, 8, 32, 128)


def case(EA=1e9):
    """The HALE case with a [root, tip] geometric twist (an input pair)."""
    c = cases.hale(EA=EA)
    c["segment"][0]["twist"] = [0.0, 0.0]
    return c


def gradient_programs():
    """{name: program}, {name: row}: solve and solve + 2 x 6 reverse gradient of morphjax, and OAS's 2 x 6
    compute_totals, for each EA."""
    run, rows = {}, {}
    for EA in EAS:
        f = case_function(case(EA), INPUTS, OUTPUTS, with_status=True)
        grad = value_and_jacobian(f, "reverse")
        run[f"solve, EA {EA:g}"] = lambda f=f: f(f.x0)
        run[f"solve + gradient, EA {EA:g}"] = lambda f=f, grad=grad: grad(f.x0)
        rows[f"solve, EA {EA:g}"] = {"what": "morphjax solve (from the undeformed state)", "EA_N": EA}
        rows[f"solve + gradient, EA {EA:g}"] = {"what": "morphjax solve + gradient, 2 outputs x 6 inputs (reverse)",
                                                "EA_N": EA}
        if oas_model.available():
            radius, thickness = tube_for_axial(EA)
            prob = oas_model.hale_problem(cases.ELEMENTS, radius=radius, thickness=thickness)
            name = f"OpenAeroStruct compute_totals, EA {EA:g}"
            run[name], sizes = oas_timing.totals(prob)
            rows[name] = {"what": f"OpenAeroStruct compute_totals, {sizes['n_of']} of x {sizes['n_wrt']} wrt "
                                  f"({sizes['mode']}), at the converged state", "EA_N": EA, **sizes}
    return run, rows


def sweep_programs():
    """The ordered, warm-started sweep of SPEEDS and a cold single solve, as programs and rows."""
    f = case_function(cases.hale(), ["flight.speed"], ["tip.position.2"], with_status=True)
    points = SPEEDS[:, None]
    run = {"ordered sweep": lambda: sweep(f, points, progress=False, ordered=True),
           "cold single solve": lambda: f(f.x0)}
    rows = {"ordered sweep": {"what": f"ordered sweep, {len(SPEEDS)} speeds 15-30 m/s, warm-started (per point)",
                              "points": len(SPEEDS)},
            "cold single solve": {"what": "cold single solve, 25 m/s", "points": 1}}
    return run, rows


def vmapped_rows(rounds, batches):
    """Per-point cost of a vmapped sweep over random flight points (speed 15-30 m/s, alpha 1-3 deg), sharded
    over all visible devices, and of a Python loop of single solves of the same points, timed in
    alternating rounds."""
    fs = case_function(cases.hale(), ["flight.speed", "flight.alpha"], OUTPUTS[:1], with_status=True)
    batched = sharded(fs, jax.devices())
    rng = np.random.default_rng(0)
    points = {n: np.stack([rng.uniform(15.0, 30.0, n), rng.uniform(1.0, 3.0, n)], axis=1) for n in batches}
    points = {n: p for n, p in points.items() if n % jax.device_count() == 0}
    run = {}
    for n, p in points.items():
        run[f"sweep {n}"] = lambda p=p: batched(p)
        run[f"loop {n}"] = lambda p=p: [fs(q) for q in p]
    first = {}
    timing = harness.time_rounds(run, rounds, outputs=first)
    rows = []
    for n in points:
        sw, lp, status = timing[f"sweep {n}"], timing[f"loop {n}"], first[f"sweep {n}"][1]
        rows.append({"batch": n, "devices": jax.device_count(), "lanes": lanes(n // jax.device_count()),
                     "compile_s": sw["compile_s"], "best_ms": 1e3 * sw["best_s"],
                     "per_point_ms": 1e3 * sw["best_s"] / n, "loop_per_point_ms": 1e3 * lp["best_s"] / n,
                     "newton_iterations": int(np.sum(status.iterations)),
                     "all_converged": bool(np.all(np.asarray(status.converged)))})
    return rows


def targets(rows, loaded):
    out = []
    for EA in EAS:
        ours, theirs = rows[f"solve + gradient, EA {EA:g}"], rows.get(f"OpenAeroStruct compute_totals, EA {EA:g}")
        what = f"solve + gradient (2 outputs x 6 inputs, reverse), EA = GA = {EA:g} N"
        bar = ">= 10x faster than OAS's compute_totals"
        if theirs is None:
            out.append(harness.target(what, bar, f"morphjax {harness.ms(ours['best_s'])} ms; OpenAeroStruct not "
                                      "installed", None))
            continue
        r = harness.ratio(theirs["best_s"], ours["best_s"], loaded)
        out.append(harness.target(what, bar, "" if r is None else f"{r:.1f}x (OAS {harness.ms(theirs['best_s'])} "
                                  f"ms, morphjax {harness.ms(ours['best_s'])} ms)", r is not None and r >= 10.0,
                                  loaded, comparative=True))
    per_point = rows["ordered sweep"]["best_s"] / len(SPEEDS)
    r = per_point / rows["cold single solve"]["best_s"]
    out.append(harness.target(f"ordered, warm-started sweep of {len(SPEEDS)} speeds 15-30 m/s, per point",
                              "<= 1/4 of a cold single solve", f"{r:.2f} ({1e3 * per_point:.2f} / "
                              f"{harness.ms(rows['cold single solve']['best_s'])} ms)", r <= 0.25, loaded))
    return out


def markdown(report):
    lines = harness.header(f"Sensitivity and sweep benchmark: {report['benchmark']}", report)
    lines += [f"Inputs: {', '.join(INPUTS)}; outputs: {', '.join(OUTPUTS)}. Gradients by implicit "
              "differentiation; the times include the solve. OpenAeroStruct's inputs: twist_cp (3), thickness_cp "
              "(2), alpha; its time excludes its analysis. Every program compiled (run) once, then timed in "
              f"alternating rounds with the others ({report['rounds']} rounds).\n",
              "| what | EA (N) | compile (s) | best (ms) | median (ms) | Newton iterations | fallbacks |",
              "|---|---|---|---|---|---|---|"]
    for r in report["rows"]:
        n = r.get("points", 1)
        lines.append(f"| {r['what']} | {r.get('EA_N', 1e9):g} | {r['compile_s']:.1f} | "
                     f"{1e3 * r['best_s'] / n:.2f} | {1e3 * r['median_s'] / n:.2f} | "
                     f"{r.get('newton_iterations', '-')} | {r.get('fallbacks', '-')} |")
    lines += harness.targets_section(report["targets"], note=None if report["openaerostruct"] else oas_model.ABSENT)
    sweeps = report["vmapped_sweep"]
    lines += ["\n## vmapped sweeps\n",
              "Random flight points (speed 15-30 m/s, alpha 1-3 deg), sharded over the devices; `lanes`: points "
              "iterated at once per device (`lanes.lanes`, refilled as points finish); beside it a Python loop "
              "of single solves of the same points:\n",
              "| batch | devices | lanes | compile (s) | batch (ms) | per point (ms) | loop, per point (ms) | "
              "loop / sweep | per Newton iteration (ms) | all converged |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {s['batch']} | {s['devices']} | {s['lanes']} | {s['compile_s']:.1f} | {s['best_ms']:.1f} | "
              f"{s['per_point_ms']:.2f} | {s['loop_per_point_ms']:.2f} | "
              f"{s['loop_per_point_ms'] / s['per_point_ms']:.2f} | {s['best_ms'] / s['newton_iterations']:.3f} | "
              f"{s['all_converged']} |" for s in sweeps]
    one, two = ({s["batch"]: s for s in sweeps if s["devices"] == d} for d in (1, 2))
    n = 32 if 32 in one and 32 in two else max(set(one) & set(two))
    lines.append(f"\nOn a CPU the work of a solve is arithmetic (Biot-Savart gradients, element tangents, LU "
                 "factorisations), which batching does not share between points, so a batch costs about as much "
                 "per point and Newton iteration as a single solve; issue 6's target (per point at batch 32 at "
                 "most a fifth of a single solve) is an accelerator's. The bar on a CPU, at batch 32: per point "
                 "at most 1.1 times the one-device loop of single solves, and less than that loop sharded on two "
                 f"devices (the two cores). Measured at batch {n}: "
                 f"{one[n]['per_point_ms'] / one[n]['loop_per_point_ms']:.2f} and "
                 f"{two[n]['per_point_ms'] / one[n]['loop_per_point_ms']:.2f} of the one-device loop.")
    return lines


def main():
    args = harness.options(__doc__, **{"--vmapped-only": "only the vmapped sweep rows, as JSON on stdout "
                                                         "(the two-device process)"})
    rounds, batches = (2, BATCHES[:2]) if args.quick else (20, BATCHES)
    if args.vmapped_only:
        print(json.dumps(vmapped_rows(3 if not args.quick else 1, batches)))
        return
    two_devices = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2", "OPENBLAS_NUM_THREADS": "1",
                   "NPROC": "4"}  # XLA:CPU pool threads for 2 devices (morphjax.sweep.host_threads)
    with harness.Load() as load, harness.blas_threads(1):
        run, rows = gradient_programs()
        sweep_run, sweep_rows = sweep_programs()
        run |= sweep_run
        rows |= sweep_rows
        first = {}
        timings = harness.time_rounds(run, rounds, outputs=first)
        vmapped = vmapped_rows(3 if not args.quick else 1, batches) + json.loads(subprocess.run(
            [sys.executable, __file__, "--vmapped-only"] + (["--quick"] if args.quick else []),
            stdout=subprocess.PIPE, text=True, check=True,
            env=os.environ | two_devices).stdout)
    harness.add_timings(rows, timings)
    status = first["ordered sweep"][1]
    rows["ordered sweep"] |= {"newton_iterations": int(np.sum(status.iterations)),
                              "fallbacks": int(np.sum(status.fallback)),
                              "all_converged": bool(np.all(status.converged))}
    for name in [f"solve, EA {EA:g}" for EA in EAS] + ["cold single solve"]:
        rows[name] |= cases.status_row(first[name][1])
    report = {"benchmark": f"HALE wing, {cases.ELEMENTS} elements / panels on the half span, 25 m/s, alpha 2 deg",
              "machine": harness.machine(), "load": load.record(), "rounds": rounds, "quick": args.quick,
              "openaerostruct": oas_timing.versions() if oas_model.available() else None,
              "rows": list(rows.values()), "vmapped_sweep": vmapped}
    report["targets"] = targets(rows, load.loaded)
    harness.write("sensitivity", report, markdown(report), args.out)


if __name__ == "__main__":
    main()
