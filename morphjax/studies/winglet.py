"""The ATR 42-300 morphing-winglet study of paper section 9: `run(directory, quick, resume)`.

Pieces, in order, each checkpointed when done (`directory/checkpoint.json`, so that `resume` continues an
interrupted run and ends with the same results):
1. `original`: the wing without winglet at every flight point, 1 g (drag, cl) and 2.5 g at dive speed (RBM);
   RBM_allow = 1.025 x its largest dive RBM over the flight (ATR42.md decision 1).
2. `fixed_flight`: one winglet (fold, shear, twist) minimising the flight drag energy sum_k w_k D_k (trapezoid
   weights over the air path), feasible at every point: |cl| <= 1 on every panel at 1 g, RBM <= RBM_allow
   at dive. `fixed_cruise`: the same constraints, minimum drag at the first cruise point (decision 3).
3. `morphing.k`: at every point k the winglet of minimum 1 g drag, feasible there; started from the
   straight winglet, from point k-1's optimum and from the fixed "flight" optimum; the best feasible kept.
4. `evaluation`: every case at every point (drag split, cl range at 1 g and at dive, RBM, alpha).
5. `actuation`: the morphing schedule's energy (paper section 9.4): straight at take-off and landing, the
   three angles changing linearly and together between points, the flight condition interpolated; per
   mechanism and transition the net work, max(work, 0) and the non-regenerative energy; shear with the skin
   stiffness of decision 6 (and the paper-fitting value as a sensitivity); actuation moments and the hinge
   reaction on the winglet (tip forces) at every point.
6. `shapes`: the deformed wings at three points, for the 3-D figure.
Optimiser: GCMMA as Svanberg publishes it (`design.SVANBERG`), design scaled to [-1, 1] (decision 4).
"""

import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from morphjax import design
from morphjax.case import load_case
from morphjax.io import write_json
from morphjax.model import topology_of
from morphjax.morphing import gauss_levels, path_integrals
from morphjax.sensitivity import case_function
from morphjax.solver import ConvergenceError
from morphjax.studies import atr42
from morphjax.studies.winglet_outputs import loads, point_values, wing_shape

__all__ = [
    "Checkpoint", "FEASIBLE", "FLIGHT", "MAXITER", "REPORT", "SKIN", "STRAIGHT", "TOL", "VARIABLES", "actuation",
    "decisions", "discussion", "mission_table", "original_wing", "run", "shape_points", "transition_labels",
    "wing_table",
]

VARIABLES = tuple(design.Variable(f"{kind}.0.angle", *atr42.BOUNDS[kind]) for kind in ("fold", "shear", "twist"))
FLIGHT = ("flight.speed", "flight.density", "flight.mach", "flight.weight", "flight.load_factor")
SKIN = "shear.0.skin_stiffness"  # a parameter of the winglet's design family, so that the shear's skin
# restraint (decision 6) needs no compilation of its own
REPORT = ("aero.induced_drag", "aero.viscous_drag", "aero.CL", "alpha", "nodes.position", "nodes.rotation",
          "morphing.fold.0.moment", "morphing.shear.0.moment", "morphing.twist.0.moment", "morphing.fold.0.reaction")
STRAIGHT = (0.0, 0.0, 0.0)
TOL, MAXITER = 1e-5, 60  # KKT residual of the scaled problem; outer iterations per optimisation
FEASIBLE = 1e-6  # largest scaled constraint violation counted as feasible


class Checkpoint:
    """The completed pieces of a run, kept in a JSON file and rewritten atomically after each piece."""

    def __init__(self, path, quick, resume):
        self.path, self.quick = Path(path), quick
        self.pieces = {}
        if resume and self.path.exists():
            data = json.loads(self.path.read_text())
            if data.get("quick") == quick:
                self.pieces = data["pieces"]

    def get(self, name, compute):
        """The piece `name`: from the checkpoint, or computed now and saved."""
        if name not in self.pieces:
            self.pieces[name] = compute()
            write_json(self.path, {"quick": self.quick, "pieces": self.pieces})
        return self.pieces[name]


def _analyses(points, quick, angles, objective_weights, rbm_allow):
    """(1 g analysis with |cl| <= 1, dive analysis with RBM <= RBM_allow) for each point index."""
    cl = design.Bound("aero.panels.cl", -atr42.CL_LIMIT, atr42.CL_LIMIT)
    rbm = design.Bound("root.bending_moment", None, rbm_allow, rbm_allow)
    out = []
    for k, w in zip(points, objective_weights):
        out += [design.Analysis(atr42.case(k, angles, quick=quick), w, (cl,)),
                design.Analysis(atr42.case(k, angles, dive=True, quick=quick), 0.0, (rbm,))]
    return out


def _problem(points, quick, weights, rbm_allow):
    return design.DesignProblem(VARIABLES, _analyses(points, quick, STRAIGHT, weights, rbm_allow), "aero.drag",
                                parameters=FLIGHT + (SKIN,), report=REPORT)


def _summary(res):
    """A design optimum as JSON numbers."""
    return {"angles": [float(a) for a in res.x], "objective": res.fun, "max_violation": res.max_violation,
            "kkt": res.kkt, "success": res.success, "message": res.message, "nit": res.nit, "nfev": res.nfev}


def _better(a, b):
    """Whether optimum a beats b: feasible first, then the lower objective (else the smaller violation)."""
    fa, fb = a["max_violation"] <= FEASIBLE, b["max_violation"] <= FEASIBLE
    if fa != fb:
        return fa
    return a["objective"] < b["objective"] if fa else a["max_violation"] < b["max_violation"]


def shape_points(n, quick):
    """The points drawn in 3-D: the first, the first cruise and the last."""
    return sorted({0, _first_cruise(quick), n - 1})


def original_wing(points, quick):
    """The wing without winglet at every point: 1 g and dive analyses, one compiled solve called per analysis
    (on a CPU the solver takes a vmapped batch's points one after another anyway, and the batched program
    compiles in about twice the time); its shapes at the `shape_points`."""
    cases = [atr42.case(k, winglet=False, dive=d, quick=quick) for k in points for d in (False, True)]
    topology = topology_of(load_case(cases[0]))
    outputs = ["aero.drag", "root.bending_moment", *REPORT[:4]]
    outputs += [f"aero.panels.cl.{i}" for i in range(topology.n_elements)]
    outputs += [f"nodes.{q}.{i}.{j}" for q in ("position", "rotation") for i in range(topology.n_chain)
                for j in range(3)]
    f = case_function(cases[0], FLIGHT, outputs, with_status=True)
    P = np.array([[f_case["flight"][p.split(".")[1]] for p in FLIGHT] for f_case in cases])
    solve = jax.jit(f)
    rows = []
    for p in P:
        y, status = solve(jnp.asarray(p))
        rows.append(dict(zip(outputs, map(float, y))) | {"converged": bool(status.converged)})
    shapes = {str(k): wing_shape(rows[2 * k], quick, False) for k in shape_points(len(points), quick)}
    return point_values(rows) | {"shapes": shapes}


def mission_table(quick):
    """The mission of ATR42.md section 3 with TAS and Mach (ISA) and the trapezoid weights."""
    rows = []
    for p in atr42.mission(quick):
        tas, mach = atr42.true_airspeed(p.eas, p.altitude)
        dive_tas, dive_mach = atr42.true_airspeed(p.dive_eas, p.altitude)
        rows.append({"phase": p.phase, "altitude": p.altitude, "eas": p.eas, "tas": tas, "mach": mach,
                     "mass": p.mass, "weight": p.mass * atr42.G0, "dive_eas": p.dive_eas, "dive_tas": dive_tas,
                     "dive_mach": dive_mach, "distance": p.distance})
    return rows


def _first_cruise(quick):
    return atr42.QUICK_POINTS.index(atr42.FIRST_CRUISE) if quick else atr42.FIRST_CRUISE


def _transitions(schedule):
    """(start angles, start point, end angles, end point) of every transition: take-off (straight -> point 1's
    angles at point 1's condition), k-1 -> k, and landing (the last point's angles -> straight there)."""
    n = len(schedule)
    return ([(STRAIGHT, 0, schedule[0], 0)] + [(schedule[k - 1], k - 1, schedule[k], k) for k in range(1, n)]
            + [(schedule[-1], n - 1, STRAIGHT, n - 1)])


def actuation(points, quick, schedule, rbm_allow, skins):
    """Work, max(work, 0) and non-regenerative energy (J) per transition and their totals (paper eqs. 22, 28,
    32) of each mechanism, and of the shear with each skin stiffness of `skins` {name: N m / rad}: on every
    transition the three angles and the 1 g flight condition (speed, density, Mach, weight) change linearly
    and together. The actuation moments at the Gauss levels come from the design family's outputs (a solve
    at each level, warm-started from the level before, the skins' restraint a parameter of the family): the
    same equilibria and moments as `api.actuation_energy`, without a compilation of their own."""
    problem = _problem(points, quick, np.zeros(len(points)), rbm_allow)
    levels = gauss_levels(load_case(problem.analyses[0].case).solver.energy_points)
    skin = problem.parameters.index(SKIN)
    stiffness = [0.0, *skins.values()]
    names = ["fold", "shear", "twist", *skins]
    per = {name: {"work": [], "clipped": [], "energy": []} for name in names}
    for a0, k0, a1, k1 in _transitions(schedule):
        a0, a1, p0, p1 = np.asarray(a0), np.asarray(a1), problem.P[2 * k0], problem.P[2 * k1]
        moments = []
        for level in levels[0]:
            p = np.repeat((p0 + level * (p1 - p0))[None], len(stiffness), axis=0)
            p[:, skin] = stiffness
            rows = problem.outputs(a0 + level * (a1 - a0), P=p)
            if not all(r["converged"] for r in rows):
                raise ConvergenceError(f"a solve on the morphing transition to point {k1 + 1} did not converge")
            moments.append([rows[0][f"morphing.{kind}.0.moment"] for kind in ("fold", "shear", "twist")]
                           + [r["morphing.shear.0.moment"] for r in rows[1:]])
        change = np.radians(np.concatenate([a1 - a0, np.repeat(a1[1] - a0[1], len(skins))]))
        work, energy = path_integrals(levels, np.array(moments), change)
        for name, w, e in zip(names, work, energy):
            per[name]["work"].append(float(w))
            per[name]["clipped"].append(max(float(w), 0.0))
            per[name]["energy"].append(float(e))
    for v in per.values():
        v |= {f"total_{m}": float(sum(v[m])) for m in ("work", "clipped", "energy")}
    for name, k in skins.items():
        per[name]["skin_stiffness"] = k
    return per


def _machine():
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}"


def run(directory="winglet", quick=False, resume=False, progress=True):
    """Run the study into `directory` (results.json, report.md, CSV files, figures/); returns the results."""
    t_start = time.perf_counter()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    check = Checkpoint(out / "checkpoint.json", quick, resume)
    n = len(atr42.mission(quick))
    points = list(range(n))
    table = mission_table(quick)
    weights = atr42.trapezoid_weights([p["distance"] for p in table])
    bar = tqdm(total=n + 7, desc="winglet study", disable=not progress)

    pieces = {}

    def step(name, compute):
        bar.set_postfix_str(name)
        t0 = time.perf_counter()
        value = check.get(name, compute)
        pieces[name] = time.perf_counter() - t0
        bar.update(1)
        return value

    original = step("original wing", lambda: original_wing(points, quick))
    rbm_allow = (1 + atr42.RBM_INCREASE) * max(original["rbm"])
    cruise = _first_cruise(quick)
    fixed = {}
    for name, w in (("fixed_flight", weights), ("fixed_cruise", np.eye(n)[cruise])):
        fixed[name] = step(name, lambda w=w, name=name: _summary(_problem(points, quick, w, rbm_allow).solve(
            STRAIGHT, tol=TOL, maxiter=MAXITER, progress=progress and f"GCMMA {name}")))
    morphing = []
    for k in points:
        def optimise(k=k):
            problem = _problem([k], quick, [1.0], rbm_allow)
            starts = {"straight": STRAIGHT, "fixed_flight": fixed["fixed_flight"]["angles"]}
            if k > 0:
                starts["previous"] = morphing[k - 1]["angles"]
            found = {name: _summary(problem.solve(x0, tol=TOL, maxiter=MAXITER,
                                                  progress=progress and f"GCMMA point {k + 1} from {name}"))
                     for name, x0 in starts.items()}
            best = min(found, key=lambda s: (found[s]["max_violation"] > FEASIBLE,
                                             found[s]["objective"] if found[s]["max_violation"] <= FEASIBLE
                                             else found[s]["max_violation"]))
            tried = {s: found[s]["objective"] if s in found else None for s in ("straight", "previous", "fixed_flight")}
            return found[best] | {"starts": tried | {"chosen": best}}
        morphing.append(step(f"morphing point {k + 1}", optimise))
    schedule = [m["angles"] for m in morphing]

    def evaluate():
        evaluation = {}
        for name, angles in (("fixed_flight", [fixed["fixed_flight"]["angles"]] * n),
                             ("fixed_cruise", [fixed["fixed_cruise"]["angles"]] * n), ("morphing", schedule)):
            rows = []
            problem = _problem(points, quick, np.zeros(n), rbm_allow)
            for k, a in zip(points, angles):
                rows += problem.outputs(np.asarray(a), P=problem.P[2 * k:2 * k + 2])
            evaluation[name] = point_values(rows)
        evaluation["loads"] = loads(rows[0::2])  # the morphing schedule's
        return evaluation
    evaluation = step("evaluation", evaluate)

    def energies():
        skins = {"shear_with_skin": atr42.skin_stiffness(), "shear_with_skin_paper": atr42.skin_stiffness(paper=True)}
        return {"actuation": actuation(points, quick, schedule, rbm_allow, skins)}
    energy = step("actuation energy", energies)

    def mirrored():  # the fixed "flight" winglet with the opposite fold: how much the fold's sign matters
        fold, shear, twist = fixed["fixed_flight"]["angles"]
        problem = _problem(points, quick, weights, rbm_allow)
        rows = problem.outputs(np.array([-fold, shear, twist]))
        values = point_values(rows)
        return {"angles": [-fold, shear, twist], "energy": float(weights @ np.asarray(values["drag"])),
                "rbm_ratio": max(values["rbm"]) / rbm_allow, "cl_min": min(values["cl_min"]),
                "cl_max": max(values["cl_max"])}
    mirror = step("mirrored fold", mirrored)

    def shapes():
        problem = _problem(points, quick, np.zeros(n), rbm_allow)
        out = {}
        for name, angles in (("morphing", schedule), ("fixed_flight", [fixed["fixed_flight"]["angles"]] * n),
                             ("fixed_cruise", [fixed["fixed_cruise"]["angles"]] * n)):
            out[name] = {str(k): wing_shape(problem.outputs(np.asarray(angles[k]), P=problem.P[2 * k:2 * k + 1])[0],
                                        quick, True) for k in shape_points(n, quick)}
        return out
    shape = {"original": original["shapes"]} | step("shapes", shapes)
    bar.close()

    original = {k: v for k, v in original.items() if k != "shapes"}
    cases = {"original": original | {"angles": None, "kkt": None},
             "morphing": evaluation["morphing"] | {"angles": schedule, "kkt": [m["kkt"] for m in morphing],
                                                   "starts": [m["starts"] for m in morphing]}}
    for name in ("fixed_flight", "fixed_cruise"):
        cases[name] = evaluation[name] | {"angles": [fixed[name]["angles"]] * n, "kkt": fixed[name]["kkt"]}
    for c in cases.values():
        c["energy"] = float(weights @ np.asarray(c["drag"]))
    for c in cases.values():
        c["relative_energy"] = c["energy"] / cases["original"]["energy"] - 1.0
    results = {
        "quick": quick, "wing": wing_table(quick), "mission": table, "weights": weights.tolist(),
        "rbm_allow": rbm_allow,
        "rbm_allow_per_point": [(1 + atr42.RBM_INCREASE) * r for r in original["rbm"]],
        "cases": cases, "transitions": transition_labels(n), **energy, "loads": evaluation["loads"], "shapes": shape,
        "decisions": decisions(), "mirrored_fold": mirror,
        "timing": {"total_s": time.perf_counter() - t_start, "pieces": pieces, "machine": _machine(),
                   "resumed": bool(resume)},
    }
    results["discussion"] = discussion(results)
    write_json(out / "results.json", results)
    return results


def discussion(results):
    """Paragraphs on where the study's numbers differ from the paper's, from the results."""
    cases, act = results["cases"], results["actuation"]
    rel = {k: 100 * c["relative_energy"] for k, c in cases.items()}
    fixed = min(("fixed_flight", "fixed_cruise"), key=lambda k: cases[k]["energy"])
    mirror = results["mirrored_fold"]
    f_fold = cases["fixed_flight"]["angles"][0][0]
    tip_z = results["shapes"]["original"]["0"]["beam"][-1][2]
    delta = 100 * (mirror["energy"] / cases["fixed_flight"]["energy"] - 1)
    out = [
        f"**Savings.** The morphing winglet saves {-rel['morphing']:.2f} % of the original wing's flight drag "
        f"energy and the better fixed winglet {-rel[fixed]:.2f} % (paper: 3.5 % and 1.6 %): a ratio of "
        f"{rel['morphing'] / rel[fixed]:.2f} against the paper's 2.2. Our original wing, stiffness, polar and "
        "mission are the estimates of ATR42.md (the paper prints neither its stiffness nor its Fig. 13 data), "
        "so absolute drags and energies differ from the paper's; its Table 5 does not add up either (footnote).",
        f"**Fold direction.** The fixed 'flight' winglet folds {f_fold:+.1f} deg (paper: 45-60 deg down). With the "
        f"fold reversed ({-f_fold:+.1f} deg, shear and twist kept) the flight drag energy changes by "
        f"{delta:+.3f} % and the largest dive RBM is "
        f"{mirror['rbm_ratio']:.4f} of the bound: " + (
            f"in this model the fold's sign matters little for a winglet of one element on a wing whose tip rises "
            f"{tip_z:.2f} m at 1 g (point 1), and which sign wins is decided by small terms (the bent wing's "
            "dihedral, the winglet's induced drag acting on the structure)." if abs(delta) < 0.5 else
            "the fold's sign matters in this model; the paper's downward fold is not what our estimated wing "
            "prefers."),
        f"**Twist.** The winglets wash out by {-cases['fixed_flight']['angles'][0][2]:.1f} deg (fixed 'flight') "
        f"and {-cases['fixed_cruise']['angles'][0][2]:.1f} deg (fixed 'cruise') (paper: about 10-15 deg): the "
        "washout moves lift inboard to meet the RBM bound, and the bound binds "
        "at the heaviest points; how much washout it takes depends on the estimated outboard torsion and "
        "bending stiffness (ATR42.md section 2).",
        f"**Actuation energy.** Without skin stiffness the morphing schedule's non-regenerative energy is "
        f"{act['fold']['total_energy']:.3g} N m (fold), {act['shear']['total_energy']:.3g} N m (shear) and "
        f"{act['twist']['total_energy']:.3g} N m (twist) (paper's Table 6: 1,387, 590 and 134 N m, its measure "
        "not named); with the 1 mm, 1 GPa skin the shear needs "
        f"{act['shear_with_skin']['total_energy']:.3g} N m (paper: 4.28e6 N m with a restraint that fits "
        "k = 4.35e6 N m/rad; ours is 3.26e6 N m/rad, ATR42.md decision 6). The morphing angles of our schedule "
        "differ from the paper's, and the energies scale with the angle changes between points.",
    ]
    return out


def transition_labels(n):
    return ["take-off -> 1"] + [f"{k} -> {k + 1}" for k in range(1, n)] + [f"{n} -> landing"]


def wing_table(quick):
    """Our model's Table 3 numbers."""
    span, area = 2 * atr42.HALF_SPAN, atr42.wing_area()
    inboard, outboard = atr42.QUICK_ELEMENTS if quick else atr42.ELEMENTS
    return {"span": span, "area": area, "aspect_ratio": span**2 / area, "root_chord": atr42.ROOT_CHORD,
            "tip_chord": atr42.TIP_CHORD, "winglet_length": atr42.WINGLET_LENGTH,
            "winglet_area": atr42.winglet_area(), "elements": inboard + outboard}


def decisions():
    """Choices of this study beyond ATR42.md, for the report."""
    return [
        "Each wing element is its own case segment: chord exact, stiffness log-linear between the ATR42.md "
        "stations at the nodes and linear within an element.",
        "Trimmed solves (lift = load factor x weight) at 1 g and at 2.5 g dive speed, both with the panel "
        "induced drag acting on the structure (paper section 5).",
        f"GCMMA stops at a KKT residual of {TOL:g} of the scaled problem (objective divided by its starting "
        f"value, RBM constraint divided by RBM_allow) or after {MAXITER} outer iterations; a point counts as "
        f"feasible when no scaled constraint exceeds {FEASIBLE:g}.",
        "Fixed winglets start from the straight winglet only; each morphing point from the straight winglet, "
        "from its predecessor's optimum and from the fixed 'flight' optimum, the best feasible kept.",
        "Actuation paths: 8 Gauss points per transition (the case's [solver] energy_points).",
    ]
