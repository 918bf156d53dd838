"""OpenAeroStruct programs to time (`harness.time_rounds`) and their one-off timings: the aerostructural
analysis from the undeformed state, `compute_totals` at the converged state, the rigid VLM, with the
iteration counts of the coupled solvers. OpenBLAS is held at 1 thread while timing (`harness.blas_threads`).
"""

import numpy as np

import harness
from oas_model import CD, CL, SURFACE_NAME, THICKNESS_CP, TWIST_CP, require, reset_states, results, vlm_problem

DEFAULT_OF = (CL, CD)
DEFAULT_WRT = (TWIST_CP, THICKNESS_CP, "alpha")  # 3 + 2 + 1 = 6 scalars with the default control points


def versions():
    """Versions of openaerostruct, openmdao, numpy, scipy (None where missing)."""
    out = {}
    for mod in ("openaerostruct", "openmdao", "numpy", "scipy"):
        try:
            out[mod] = __import__(mod).__version__
        except ImportError:
            out[mod] = None
    return out


def analysis(prob):
    """(run, setup) for `harness.time_rounds`: one converged analysis (`run_model`: geometry, tube
    properties, stiffness assembly, the coupled solve, the performance functionals) after `reset_states`
    (untimed: zero displacements, loads and circulations; trimmed, alpha at its guess)."""
    return prob.run_model, lambda: reset_states(prob)


def totals(prob, of=DEFAULT_OF, wrt=DEFAULT_WRT):
    """(run, sizes) for `harness.time_rounds`: `prob.compute_totals(of, wrt)` at the converged state (one
    analysis from zero is run here first; OAS linearises and solves with the coupled group's DirectSolver
    on its assembled CSC Jacobian, one LU per call). sizes: n_of, n_wrt (scalars) and OpenMDAO's mode
    ('auto': fwd when the outputs have at least as many scalars as the inputs, else rev)."""
    of, wrt = list(of), list(wrt)
    reset_states(prob)
    prob.run_model()
    n_of = sum(int(np.size(prob.get_val(n))) for n in of)
    n_wrt = sum(int(np.size(prob.get_val(n))) for n in wrt)
    sizes = {"of": of, "wrt": wrt, "n_of": n_of, "n_wrt": n_wrt, "mode": "fwd" if n_of >= n_wrt else "rev"}
    return (lambda: prob.compute_totals(of=of, wrt=wrt)), sizes


def count_iterations(prob):
    """One run from zero with counters on the solvers' iterations (a wrapper on this instance only):
    coupled_iterations_total (every NLBGS / Newton iteration of the coupled group),
    coupled_iterations_last_solve and, trimmed, trim_newton_iterations."""
    counts = {"coupled": 0, "trim": 0}

    def wrap(solver, key):
        orig = solver._single_iteration

        def counted(*a, **k):
            counts[key] += 1
            return orig(*a, **k)

        solver._single_iteration = counted
        return orig

    coupled_nl = prob._oas_coupled.nonlinear_solver
    o1 = wrap(coupled_nl, "coupled")
    tg = prob._oas_trim_group
    o2 = wrap(tg.nonlinear_solver, "trim") if tg is not None else None
    try:
        reset_states(prob)
        prob.run_model()
    finally:
        coupled_nl._single_iteration = o1
        if o2 is not None:
            tg.nonlinear_solver._single_iteration = o2
    out = {"coupled_iterations_total": counts["coupled"],
           "coupled_iterations_last_solve": int(coupled_nl._iter_count)}
    if tg is not None:
        out["trim_newton_iterations"] = counts["trim"]
    return out


def time_analysis(prob, rounds=20, blas=1):
    """The analysis from the undeformed state timed alone (`analysis`; blas: OpenBLAS threads, None: as
    is): `harness.time_rounds`'s entry, the iteration counts (`count_iterations`) and `results(prob)`."""
    require()
    run, setup = analysis(prob)
    with harness.blas_threads(blas):
        out = harness.time_rounds({"analysis": run}, rounds, {"analysis": setup})["analysis"]
        out.update(count_iterations(prob))
    out.update({"solver": prob.oas_meta["solver"], "trimmed": prob.oas_meta["trimmed"], "blas_threads": blas})
    return out | results(prob)


def time_totals(prob, of=DEFAULT_OF, wrt=DEFAULT_WRT, rounds=10, blas=1):
    """`compute_totals` timed alone (`totals`): `harness.time_rounds`'s entry (first_s: the first call,
    which also builds OpenMDAO's total-Jacobian bookkeeping), the sizes and the Jacobian
    ({"of, wrt": nested list})."""
    require()
    with harness.blas_threads(blas):
        run, sizes = totals(prob, of, wrt)
        out = harness.time_rounds({"totals": run}, rounds)["totals"]
        J = run()
    return out | sizes | {"blas_threads": blas,
                          "jacobian": {f"{k[0]}, {k[1]}": np.asarray(v).tolist() for k, v in J.items()}}


def time_vlm(n_panels_half=20, rounds=50, blas=1):
    """OAS's aero-only VLM analysis on the same (rigid) mesh timed alone: `run_model` of the geometry group +
    `AeroPoint` (influence matrices, dense LU solve, forces, CL/CD on 32 m^2); with CL, CD and L_N."""
    prob = vlm_problem(n_panels_half)
    with harness.blas_threads(blas):
        out = harness.time_rounds({"vlm": prob.run_model}, rounds)["vlm"]
    return out | {"n_panels_half": n_panels_half, "blas_threads": blas,
                  "CL": float(prob.get_val("aero_point_0.CL")[0]), "CD": float(prob.get_val("aero_point_0.CD")[0]),
                  "L_N": float(prob.get_val(f"aero_point_0.{SURFACE_NAME}_perf.L", units="N")[0])}
