"""Static aeroelastic benchmark (issues 4 and 13): the HALE wing, 20 elements / 20 panels on the half span,
25 m/s, alpha 2 deg, solved from the undeformed state, for EA = GA_chord = GA_normal = 1e9 and 1e8 N, beside
OpenAeroStruct's aerostructural analysis of the same wing (linear tube beam, its E*A matched, started from zero
each time) when the `openaerostruct` extra is installed; and `solve_case` (compiled, no energy path) beside the
compiled solve of the same case.

morphjax is timed through `case_function` (what an optimiser or a sweep calls); every program is run once
first (compilation) and then timed with the others in alternating rounds, in one process (`harness`), with
OpenBLAS at 1 thread for both codes. On a loaded machine the ratios are not published.
Writes benchmarks/results/aeroelastic.json and .md.
Run: .venv/bin/python benchmarks/bench_aeroelastic.py [--quick] [--out DIR]
"""

import numpy as np

import cases
import harness
import oas_model
import oas_timing
from morphjax import solve_case
from morphjax.sensitivity import case_function
from oas_wing import tube_for_axial

OUTPUTS = ["tip.position.2", "aero.CL", "aero.lift"]
EAS = (1e9, 1e8)


def morphjax_program(case, inputs):
    """(zero-argument solve from the undeformed state, its row) of `case_function(case, inputs, OUTPUTS)`;
    compile_s: its first call."""
    f = case_function(case, inputs, OUTPUTS, with_status=True)
    (y, status), first_s = harness.first_call(lambda: f(f.x0))
    y = np.asarray(y)
    return (lambda: f(f.x0)), cases.status_row(status) | {"compile_s": first_s, "tip_z_m": float(y[0]),
                                                          "CL": float(y[1]), "lift_N": float(y[2])}


def programs():
    """{name: program}, {name: untimed set-up}, {name: row} of everything this benchmark times."""
    run, setup, rows = {}, {}, {}
    for EA in EAS:
        name = f"morphjax, EA {EA:g}"
        run[name], rows[name] = morphjax_program(cases.hale(EA=EA), ["flight.alpha"])
        rows[name] |= {"code": "morphjax (nonlinear)", "case": "untrimmed, alpha 2 deg", "EA_N": EA}
        if oas_model.available():
            name = f"OpenAeroStruct, EA {EA:g}"
            radius, thickness = tube_for_axial(EA)
            prob = oas_model.hale_problem(cases.ELEMENTS, radius=radius, thickness=thickness)
            run[name], setup[name] = oas_timing.analysis(prob)
            rows[name] = {"code": "OpenAeroStruct (linear tube)", "case": "untrimmed, alpha 2 deg", "EA_N": EA,
                          "tube": {"radius_m": radius, "thickness_m": thickness},
                          **oas_timing.count_iterations(prob), **oas_model.results(prob)}
    name = "morphjax, trimmed"
    run[name], rows[name] = morphjax_program(cases.hale(alpha=1.0, weight=280.0), ["flight.weight"])
    rows[name] |= {"code": "morphjax (nonlinear)", "case": "trimmed to 280 N from alpha 1 deg", "EA_N": 1e9}
    case = cases.hale()
    run["solve_case"] = lambda: solve_case(case)
    rows["solve_case"] = {"code": "morphjax `solve_case`", "case": "untrimmed, alpha 2 deg", "EA_N": 1e9}
    run["compiled solve"], compile_s, solution = cases.compiled_solve(case)
    rows["compiled solve"] = {"code": "morphjax `equilibrium.solve`, compiled", "case": "untrimmed, alpha 2 deg",
                              "EA_N": 1e9, "compile_s": compile_s, **cases.status_row(solution.status)}
    return run, setup, rows


def targets(rows, loaded):
    """Issue 13's targets measured here."""
    out = []
    for EA in EAS:
        ours, theirs = rows[f"morphjax, EA {EA:g}"], rows.get(f"OpenAeroStruct, EA {EA:g}")
        what = f"HALE 20/20, 2 deg, from the undeformed state, EA = GA = {EA:g} N"
        if theirs is None:
            out.append(harness.target(what, ">= 10x faster than OAS's analysis",
                                      f"morphjax {harness.ms(ours['best_s'])} ms; OpenAeroStruct not installed", None))
            continue
        r = harness.ratio(theirs["best_s"], ours["best_s"], loaded)
        out.append(harness.target(what, ">= 10x faster than OAS's analysis (aim: morphjax 3 ms)",
                                  f"{r:.1f}x (OAS {harness.ms(theirs['best_s'])} ms, morphjax "
                                  f"{harness.ms(ours['best_s'])} ms)" if r is not None else "",
                                  r is not None and r >= 10.0, loaded, comparative=True))
    r = rows["solve_case"]["best_s"] / rows["compiled solve"]["best_s"]
    out.append(harness.target("`solve_case` (compiled, no energy path) / compiled solve, HALE EA 1e9",
                              "<= 2", f"{r:.2f} ({harness.ms(rows['solve_case']['best_s'])} / "
                              f"{harness.ms(rows['compiled solve']['best_s'])} ms)", r <= 2.0, loaded))
    return out


def markdown(report):
    lines = harness.header(f"Static aeroelastic benchmark: {report['benchmark']}", report)
    lines += ["Every program compiled (run) once, then timed in alternating rounds with the others "
              f"({report['rounds']} rounds); best and median wall time; OpenBLAS at 1 thread. OpenAeroStruct's "
              "tube has the wing's EI and GJ and the EA of the row (`oas_wing.tube_for_axial`).\n",
              "| code | case | EA (N) | compile (s) | best (ms) | median (ms) | iterations | steps | tip z (m) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in report["rows"]:
        its = (f"{r['coupled_iterations_last_solve']} (NLBGS)" if "coupled_iterations_last_solve" in r
               else r.get("newton_iterations", "-"))
        tip = r.get("tip_z_m")
        lines.append(f"| {r['code']} | {r['case']} | {r['EA_N']:g} | {r['compile_s']:.1f} | "
                     f"{harness.ms(r['best_s'])} | {harness.ms(r['median_s'])} | {its} | "
                     f"{r.get('continuation_steps', '-')} | {'-' if tip is None else f'{tip:.3f}'} |")
    lines += harness.targets_section(report["targets"], note=None if report["openaerostruct"] else oas_model.ABSENT)
    return lines


def main():
    args = harness.options(__doc__)
    rounds = 3 if args.quick else 30
    with harness.Load() as load, harness.blas_threads(1):
        run, setup, rows = programs()
        timings = harness.time_rounds(run, rounds, setup)
    harness.add_timings(rows, timings)
    report = {"benchmark": f"HALE wing, {cases.ELEMENTS} elements / panels on the half span, 25 m/s",
              "machine": harness.machine(), "load": load.record(), "rounds": rounds, "quick": args.quick,
              "openaerostruct": oas_timing.versions() if oas_model.available() else None,
              "rows": list(rows.values())}
    report["targets"] = targets(rows, load.loaded)
    harness.write("aeroelastic", report, markdown(report), args.out)


if __name__ == "__main__":
    main()
