"""OpenAeroStruct reference for morphjax's performance comparisons (REFERENCES.md E1, DESIGN.md section 7): the
HALE wing's aerostructural analysis (OAS's NLBGS and OpenMDAO's Newton), trimmed analyses, `compute_totals`
of several sizes (checked against central differences), the rigid VLM and the panel convergence, all timed
with `harness` (OpenBLAS at 1 thread). The model: `oas_model`, its tube: `oas_wing`, the timed programs:
`oas_timing`. Writes benchmarks/results/oas_hale.json and .md.
Run: .venv/bin/python benchmarks/oas_reference.py [--quick] [--out DIR] [--md-only]
"""

import json
import time

import harness
from oas_model import CD, CL, FAILURE, FUELBURN, INSTALL_HINT, THICKNESS_CP, TIP, TWIST_CP, available, \
    hale_problem, reset_states
from oas_timing import time_analysis, time_totals, time_vlm, versions


def _strip(d):
    return {k: v for k, v in d.items() if k not in ("times_s", "jacobian")}


def _fd_check(prob, h=1e-4):
    """Central finite difference of CL and tip deflection w.r.t. alpha (deg) from two analyses."""
    a0 = float(prob.get_val("alpha", units="deg")[0])
    vals = []
    for a in (a0 + h, a0 - h):
        prob.set_val("alpha", a, units="deg")
        reset_states(prob)
        prob.run_model()
        vals.append((float(prob.get_val(CL)[0]), float(prob.get_val(TIP)[2])))
    prob.set_val("alpha", a0, units="deg")
    reset_states(prob)
    prob.run_model()
    return {"dCL_dalpha_fd": (vals[0][0] - vals[1][0]) / (2 * h),
            "dtipz_dalpha_fd": (vals[0][1] - vals[1][1]) / (2 * h)}


def runs(quick):
    """Every reference run: the report dictionary (without machine and load)."""
    n = 2 if quick else 1  # divides the repeat counts
    out = {"versions": versions(),
           "timing": ("harness.time_rounds: best (minimum) and median wall clock (perf_counter) of the rounds "
                      "after a first call; cpu_* = process CPU time of the same calls; OpenBLAS limited to 1 "
                      "thread during the timings (see blas_default)"),
           "blas_default": harness.blas_threads_now()}

    # 1. aerostructural analysis from zero, 20 panels, alpha 2 deg (NLBGS, OAS's default solver)
    t0 = time.perf_counter()
    prob = hale_problem(20)
    build_s = time.perf_counter() - t0
    out["problem"] = {k: v for k, v in prob.oas_meta.items() if k != "coupled_outputs"} | {"build_s": build_s}
    ana = time_analysis(prob, rounds=30 // n)
    ana["build_s"] = build_s
    out["analysis_nlbgs"] = ana
    # the same analysis with OpenBLAS's default thread count, for the record
    out["analysis_nlbgs_blas_default"] = _strip(time_analysis(prob, rounds=10 // n, blas=None))

    # 2. derivatives at that state
    wrt6 = (TWIST_CP, THICKNESS_CP, "alpha")
    tot = {"2x6": time_totals(prob, of=(CL, CD), wrt=wrt6, rounds=15 // n),
           "2x6_CL_failure": time_totals(prob, of=(CL, FAILURE), wrt=wrt6, rounds=10 // n),
           "1x3": time_totals(prob, of=(CL,), wrt=(TWIST_CP,), rounds=15 // n),
           "10x3": time_totals(prob, of=(TIP, CL, CD, FAILURE, FUELBURN), wrt=(TWIST_CP,), rounds=15 // n),
           "7x1_tip_CL_alpha": time_totals(prob, of=(TIP, CL), wrt=("alpha",), rounds=10 // n)}
    fd = _fd_check(prob)
    jac_alpha = tot["7x1_tip_CL_alpha"]["jacobian"]
    fd["dCL_dalpha_totals"] = jac_alpha[f"{CL}, alpha"][0][0]
    fd["dtipz_dalpha_totals"] = jac_alpha[f"{TIP}, alpha"][2][0]
    out["totals"] = tot
    out["totals_fd_check"] = fd

    # 3. the coupled group converged by OpenMDAO's Newton instead (assembled Jacobian each iteration)
    out["analysis_newton"] = time_analysis(hale_problem(20, solver="newton"), rounds=5)

    # 4. trimmed: W = the untrimmed lift at 2 deg, so alpha must come back 2 deg; and W = 250 N
    out["trimmed"] = {}
    for ts in ("newton", "broyden"):
        for w in (ana["L_N"], 250.0):
            key = f"{ts}_W{w:.3f}"
            out["trimmed"][key] = time_analysis(hale_problem(20, trimmed=True, weight=w, trim_solver=ts), rounds=5)
            out["trimmed"][key] |= {"weight_N": w, "trim_solver": ts}

    # 5. aero-only VLM on the rigid mesh
    out["vlm"] = {str(p): time_vlm(p, rounds=(50 if p <= 40 else 20) // n) for p in (20, 40, 80)}

    # 6. panel convergence of the aerostructural result (alpha 2 and 4 deg)
    out["convergence"] = {f"alpha{a:g}_n{p}": _strip(time_analysis(hale_problem(p, alpha_deg=a),
                                                                   rounds=3 if p >= 40 else 10 // n))
                          | {"n_panels_half": p} for a in (2.0, 4.0) for p in ((10, 20) if quick else (10, 20, 40, 80))}
    return out


def main():
    args = harness.options(__doc__, **{"--md-only": "rewrite the .md from the .json of --out"})
    if args.md_only:
        data = json.loads((args.out / "oas_hale.json").read_text())
        harness.write("oas_hale", data, _markdown(data), args.out)
        return
    if not available():
        raise SystemExit(INSTALL_HINT)
    with harness.Load() as load:
        out = {"machine": harness.machine()} | runs(args.quick)
    out["load"] = load.record()
    harness.write("oas_hale", out, _markdown(out), args.out)


def _result_row(case, alpha, r):
    return (f"| {case} | {alpha} | {r['L_N']:.3f} | {r['CL']:.5f} | {r['CD']:.6f} | {r['tip_dz_m']:.4f} | "
            f"{r['tip_twist_deg']:.4f} | {r['tip_dx_m']:.4f} | {r['coupled_iterations_total']} | "
            f"{harness.ms(r['best_s'])} |")


def _markdown(out):
    """The report's Markdown lines."""
    v, p = out["versions"], out["problem"]
    tube = p["tube"]
    ana, an = out["analysis_nlbgs"], out["analysis_newton"]
    L = harness.header("OpenAeroStruct reference: HALE wing (`benchmarks/oas_reference.py`)", out)
    L.append(f"OpenAeroStruct {v['openaerostruct']}, OpenMDAO {v['openmdao']}, NumPy {v['numpy']}, "
             f"SciPy {v['scipy']}.\n")
    L.append("Times: best (minimum) wall time of the rounds, median in brackets; OpenBLAS held at 1 "
             "thread during timing (with its default of 2 threads the analysis took "
             f"{harness.ms(out['analysis_nlbgs_blas_default']['best_s'])} ms best "
             f"[{harness.ms(out['analysis_nlbgs_blas_default']['median_s'])}] in this run). Analyses start from the "
             "undeformed, unloaded state each time (displacements, loads, circulations zero).\n")
    L.append("## Model\n")
    L.append(f"Patil–Hodges wing (REFERENCES.md E1): half span 16 m, chord 1 m, rectangular, symmetric half "
             f"model, {p['n_panels_half']} uniform spanwise panels = {p['n_panels_half']} tube elements, "
             "one chordwise panel (num_x = 2), spar at 50% chord, 25 m/s, rho 0.0889, no viscous/wave "
             "drag, `struct_weight_relief=False`, no fuel or point masses: no gravity at all. CL on the "
             "fixed area 32 m^2 (`user_specified_Sref`).\n")
    L.append(f"Tube: r = {tube['radius']} m, t = {tube['thickness']} m, I = {tube['I']:.6e} m^4, "
             f"J = 2I; E = EI/I = {tube['E']:.6e} Pa, G = GJ/J = {tube['G']:.6e} Pa, so EI_flap = "
             f"{tube['EI_flap']:.1f}, GJ = {tube['GJ']:.1f} N m^2 exactly; EI_edge = {tube['EI_edge']:.1f} "
             f"(not 5e6: a tube has I_y = I_z); EA = {tube['EA']:.3e} N. OAS's beam is linear.\n")
    L.append("## Timings (20 panels, alpha 2 deg)\n")
    L.append("| what | best (ms) | median (ms) | iterations |")
    L.append("|---|---|---|---|")
    L.append(f"| problem build (setup + final_setup + zero-state pass) | {harness.ms(ana['build_s'])} | | |")
    L.append(f"| aerostructural analysis, NLBGS + Aitken (OAS default, atol 1e-7) | {harness.ms(ana['best_s'])} | "
             f"{harness.ms(ana['median_s'])} | {ana['coupled_iterations_total']} NLBGS |")
    L.append(f"| aerostructural analysis, OpenMDAO Newton + DirectSolver | {harness.ms(an['best_s'])} | "
             f"{harness.ms(an['median_s'])} | {an['coupled_iterations_total']} Newton |")
    for k, r in out["trimmed"].items():
        L.append(f"| trimmed (BalanceComp, {r['trim_solver']}, W = {r['weight_N']:.2f} N, alpha from "
                 f"1 deg) | {harness.ms(r['best_s'])} | {harness.ms(r['median_s'])} | {r['trim_newton_iterations']} "
                 f"{r['trim_solver']}, {r['coupled_iterations_total']} NLBGS |")
    for k, r in out["totals"].items():
        L.append(f"| compute_totals `{k}`: {r['n_of']} of x {r['n_wrt']} wrt ({r['mode']}; first call "
                 f"{harness.ms(r['first_s'])}) | {harness.ms(r['best_s'])} | {harness.ms(r['median_s'])} | |")
    for n, r in out["vlm"].items():
        L.append(f"| aero-only VLM, rigid, {n} panels | {harness.ms(r['best_s'])} | {harness.ms(r['median_s'])} | |")
    L.append("")
    L.append("compute_totals cases: " + "; ".join(
        f"{k}: of {', '.join(r['of'])} wrt {', '.join(r['wrt'])}" for k, r in out["totals"].items()) + ".\n")
    fd = out["totals_fd_check"]
    L.append(f"Check: dCL/dalpha = {fd['dCL_dalpha_totals']:.6f} /deg (totals) vs {fd['dCL_dalpha_fd']:.6f} "
             f"(central FD); dtip_z/dalpha = {fd['dtipz_dalpha_totals']:.6f} vs "
             f"{fd['dtipz_dalpha_fd']:.6f} m/deg.\n")
    L.append("## Results (OAS, linear tube beam)\n")
    L.append("| case | alpha (deg) | L (N) | CL | CD | tip dz (m) | tip twist (deg) | tip dx (m) | "
             "NLBGS it. | best (ms) |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    L += [_result_row(f"{r['n_panels_half']} panels", f"{r['alpha_deg']:g}", r) for r in out["convergence"].values()]
    L += [_result_row(f"trimmed {r['trim_solver']}, W = {r['weight_N']:.3f} N, 20 panels", f"{r['alpha_deg']:.6f}", r)
          for r in out["trimmed"].values()]
    for n, r in out["vlm"].items():
        L.append(f"| rigid VLM, {n} panels | 2 | {r['L_N']:.3f} | {r['CL']:.5f} | {r['CD']:.6f} | 0 | 0 | 0 "
                 f"| | {harness.ms(r['best_s'])} |")
    L.append("")
    L.append("tip dz: vertical displacement of the tip beam node (linear beam: the tip stays at |y| ~ 16 m); "
             "tip twist: rotation about +y, nose up positive; tip dx: chordwise, negative = forward (the "
             "body-axis force is -L sin(alpha) + D cos(alpha) < 0), with EI_edge = 2e4 instead of 5e6. "
             "For comparison (REFERENCES.md E1), nonlinear beam + 3-D VLM (SHARPy) at 2 deg: tip at "
             "(y, z) = (15.599, 3.326) m; at 4 deg (14.87, 5.508) m. OAS's linear beam does not shorten "
             "the span and overpredicts the deflection.\n")
    L.append("## Notes\n")
    L.append(f"- The coupled group holds {p['coupled_size']} outputs (influence matrices included). OAS's "
             "default linear solver for it is a DirectSolver on the assembled CSC Jacobian, so every "
             "compute_totals call (and every OpenMDAO Newton iteration) linearises all components and "
             "factorises that matrix with SuperLU; a cProfile of one 2x6 call while writing this script "
             "put about 2/3 of its time in SuperLU's factorisation, the rest in compute_partials and "
             "the two adjoint solves. This is why 1x3, 2x6 and 10x3 cost about the same.")
    L.append("- The NLBGS iteration count is for OAS's default tolerance (atol 1e-7 on the norm of the "
             "coupled group's output change, all outputs in their own units), from zero loads.")
    L.append("- Trimmed: an OpenMDAO BalanceComp (residual (L - W)/W, alpha its output) in a group with "
             "the aerostructural point, started from alpha = 1 deg (alpha = 0 gives zero lift and a NaN "
             "in OAS's Breguet fuel burn, L/D = 0/0). W = the untrimmed 2-deg lift returns alpha = 2 deg.")
    L.append("- OpenBLAS's default of one thread per core makes the analysis 2-3 times slower while other "
             "processes keep the machine busy (thread hand-off in the vector norms of NLBGS/Aitken; process "
             "CPU time about equal to wall time), hence the 1-thread timings; on a quiet machine the two are "
             "about equal (compare the row above).")
    return L


if __name__ == "__main__":
    main()
