"""The ATR 42 winglet study's report: `results.json` (notes/winglet_results_schema.md) -> report.md and CSVs.

Pure post-processing of the results dictionary: no solve, no JAX. `write_report` checks it first
(`winglet_results.check_results` names the first missing or malformed key), then writes `report.md` (paper
section 9 beside ours, Tables 3-6, decisions, per-point tables) and the CSV files, each atomically.
"""

import math
from pathlib import Path

from morphjax.io import write_csv, write_text
from morphjax.studies.winglet_results import (ANGLES, CASES, LABELS, LOAD_KEYS, MEASURES, MECHANISMS, PER_POINT_KEYS,
                                              POINT_KEYS, RBM_ACTIVE, START_KEYS, WINGLETS, active_points,
                                              check_results, descent_shear_back, phase, relative)

__all__ = ["DECISIONS", "FIGURES", "FOOTNOTE", "PAPER_ACTUATION", "PAPER_BOUNDS", "PAPER_ENERGY", "PAPER_RELATIVE",
           "PAPER_WING", "num", "pct", "write_report"]


def _csv(path, header, rows):
    """One CSV file: a header line, then the rows (floats written with repr precision; None empty)."""
    return write_csv(path, header, (["" if v is None else v for v in row] for row in rows))


def _csv_files(results, directory):
    """mission.csv, drag.csv, angles.csv (one row per point), actuation.csv (per transition), loads.csv."""
    mission, cases, n = results["mission"], results["cases"], len(results["mission"])
    points = [[k + 1, mission[k]["phase"]] for k in range(n)]
    keys = POINT_KEYS[1:]
    paths = [_csv(directory / "mission.csv", ["point", "phase", *keys, "trapezoid_weight"],
                  [p + [mission[k][key] for key in keys] + [results["weights"][k]] for k, p in enumerate(points)])]
    per_case = ("drag", "relative_drag", *PER_POINT_KEYS[1:])
    header = ["point", "phase", *[f"{c}_{key}" for c in CASES for key in per_case]]
    rows = []
    for k, p in enumerate(points):
        d0 = cases["original"]["drag"][k]
        rows.append(p + [cases[c]["drag"][k] / d0 - 1.0 if key == "relative_drag" else cases[c][key][k]
                         for c in CASES for key in per_case])
    paths.append(_csv(directory / "drag.csv", header, rows))
    header = ["point", "phase", *[f"{c}_{a}" for c in WINGLETS for a in ANGLES], "morphing_kkt",
              *[f"start_{s}" for s in START_KEYS]]
    starts = cases["morphing"]["starts"]
    paths.append(_csv(directory / "angles.csv", header,
                      [p + [a for c in WINGLETS for a in cases[c]["angles"][k]] + [cases["morphing"]["kkt"][k]]
                       + [starts[k][s] for s in START_KEYS] for k, p in enumerate(points)]))
    act = results["actuation"]
    header = ["transition", *[f"{m}_{q}" for m in MECHANISMS for q in MEASURES]]
    paths.append(_csv(directory / "actuation.csv", header,
                      [[t, *[act[m][q][j] for m in MECHANISMS for q in MEASURES]]
                       for j, t in enumerate(results["transitions"])]))
    paths.append(_csv(directory / "loads.csv", ["point", "phase", *LOAD_KEYS],
                      [p + [results["loads"][key][k] for key in LOAD_KEYS] for k, p in enumerate(points)]))
    return paths


# paper numbers (ATR42.md section 1, from paper section 9)
PAPER_WING = {"span": 24.60, "area": 54.70, "aspect_ratio": 11.10, "root_chord": 2.57, "tip_chord": 1.45,
              "winglet_length": 1.5}  # Table 3 and the winglet text of section 9
PAPER_BOUNDS = {"fold": 90.0, "shear": 60.0, "twist": 57.0}  # Table 4, deg, symmetric
PAPER_ENERGY = {"original": 4.96e9, "morphing": 4.53e9, "fixed_cruise": 4.62e9, "fixed_flight": 4.62e9}  # Table 5
PAPER_RELATIVE = {"morphing": -0.035, "fixed_cruise": -0.016, "fixed_flight": -0.016}  # Table 5
PAPER_ACTUATION = {"fold": 1387.0, "shear": 590.0, "twist": 134.0, "shear_with_skin": 4.28e6}  # Table 6, 9.4
PAPER_SKIN_SHARE, PAPER_DESCENT_SHARE = 0.05, 0.44  # section 9.4
PAPER_93 = ("Section 9.3 [paper]: morphing beats both fixed winglets; the two fixed ones barely differ; fixed "
            "winglets: fold 45–60° down, shear 60° (to its bound), twist about 10–15° washout; the morphing "
            "winglet folds down and washes out when heavy, extends toward 0° fold as weight falls, keeps the RBM "
            "near its bound for much of the flight except in descent.")  # ATR42.md section 1, verbatim
FOOTNOTE = ("¹ The paper's Table 5 does not add up: 4.53/4.96 is −8.7 %, not −3.5 %, and both printed "
            "percentages imply an original of about 4.69e9 N m. Compare the relative changes and the ratio of "
            "savings morphing/fixed (≈ 2.2), not the absolute energies.")
DECISIONS = (  # ATR42.md section 4, as the study applies them
    "RBM bound absolute: RBM_allow = 1.025 × the original wing's largest 2.5 g dive RBM over the flight = "
    "{rbm_allow} N m (trimmed, lift = 2.5 × weight at the point's dive TAS and Mach); the per-point variant "
    "(1.025 × the original's RBM at the same point) is reported as a sensitivity.",
    "cl constraint on the 1 g analysis at the point's own speed; the 2.5 g dive values are reported too.",
    "Fixed \"cruise\": objective at the first cruise point (point {cruise}), constraints at every point; fixed "
    "\"flight\": objective Σ w_k D_k with the trapezoid weights, constraints at every point.",
    "GCMMA as Svanberg publishes it (default asymptote and move settings), design variables scaled to [−1, 1]; "
    "each morphing point started from the straight winglet, its predecessor's optimum and the fixed "
    "\"flight\" optimum, the best kept; a failed solve at a trial point counts as infeasible (step shrunk).",
    "Actuation energy per mechanism and transition in three measures (net work, the per-transition clip "
    "max(work, 0), the non-regenerative ∫ max(M dθ, 0)); straight → point 1 at point 1's condition, k−1 → k "
    "with the condition interpolated linearly, point {n} → straight at landing.",
    "Skin stiffness of shear: moment k ψ with k = G t × 2 × winglet planform area = {k} N m/rad (two skins); "
    "the paper's 4.28e6 N m fits k ≈ {k_paper} N m/rad, reported as a sensitivity, not adopted. No warping "
    "restraint of twist.",
    "Tip forces: the fold-hinge reaction on the winglet, in the lift direction and the wing's chordwise "
    "direction.")
FIGURES = {12: ("fig12_shapes.png", "wing and winglet at 1 g, a few points"), 13: ("fig13_mission.png", "mission"),
           14: ("fig14_original_drag.png", "original wing's drag"),
           15: ("fig15_relative_drag.png", "relative drag of the three winglets"),
           16: ("fig16_rbm.png", "dive RBM against its bound"), 17: ("fig17_fold.png", "fold angle"),
           18: ("fig18_shear.png", "shear angle"), 19: ("fig19_twist.png", "twist angle"),
           20: ("fig20_fold_loads.png", "tip force in lift direction and fold moment"),
           21: ("fig21_fold_energy.png", "fold energy per transition"),
           22: ("fig22_shear_loads.png", "chordwise tip force and shear moment"),
           23: ("fig23_shear_energy.png", "shear energy per transition"),
           24: ("fig24_twist_moment.png", "twist moment"),
           25: ("fig25_twist_energy.png", "twist energy per transition"),
           26: ("fig26_shear_skin_energy.png", "shear energy with skin stiffness")}


def num(x, digits=3):
    """A number for a table: `digits` significant figures, 4.53e9 style outside [1e-3, 1e5); None -> '—'."""
    if x is None or isinstance(x, int):
        return "—" if x is None else str(x)
    x = float(x)
    if x == 0.0 or x != x or abs(x) == float("inf"):
        return f"{x:g}"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{max(0, digits - 1 - int(math.floor(math.log10(abs(x)))))}f}"
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def pct(fraction, decimals=1):
    """A relative change as a signed percentage, e.g. -0.035 -> '-3.5 %'; None -> '—'."""
    return "—" if fraction is None else f"{100.0 * fraction:+.{decimals}f} %"


def _md(header, rows):
    """A pasteable Markdown table."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *["| " + " | ".join(str(v) for v in row) + " |" for row in rows]]


def _ratio(saving, other):
    """Ratio of two relative savings (negative fractions), None where the second saves nothing."""
    return saving / other if other < 0 else None


def _computed(results):
    """Title, what was computed, the decisions."""
    w, mission, n = results["wing"], results["mission"], len(results["mission"])
    counts = {}
    for point in mission:
        counts[phase(point)] = counts.get(phase(point), 0) + 1
    cruise = next((k + 1 for k, p in enumerate(mission) if phase(p) == "cruise"), None)
    skin, paper = results["actuation"]["shear_with_skin"], results["actuation"]["shear_with_skin_paper"]
    fill = {"rbm_allow": num(results["rbm_allow"]), "cruise": cruise, "n": n, "k": num(skin["skin_stiffness"]),
            "k_paper": num(paper["skin_stiffness"])}
    return [f"# ATR 42-300 morphing winglet (paper section 9){' — quick run' if results['quick'] else ''}", "",
            "## What was computed", "",
            f"- **Model**: half wing of {num(w['span'] / 2)} m, {w['elements']} beam elements, and one winglet "
            f"element of {num(w['winglet_length'])} m ({num(w['winglet_area'])} m² planform) at the tip; "
            "corotational beam with Weissinger aerodynamics (Prandtl–Glauert), lift, viscous and induced drag "
            "and moment acting on the structure (paper section 5); planform, stiffness and polar of ATR42.md "
            "section 2. The original wing is the same mesh without the winglet.",
            f"- **Mission**: {n} flight points, {num(mission[-1]['distance'] / 1e3)} km along the air path ("
            + ", ".join(f"{c} {p}" for p, c in counts.items()) + f"); mass {num(mission[0]['mass'])} → "
            f"{num(mission[-1]['mass'])} kg (ATR42.md section 3).",
            "- **Analyses** per point: trimmed at 1 g at the point's speed (drag, panel cl) and at 2.5 g at its "
            "dive speed (root bending moment, RBM).",
            "- **Constraints**: every panel's 1 g cl within [−1, 1]; dive RBM ≤ RBM_allow = "
            f"{num(results['rbm_allow'])} N m. **Design variables**: fold, shear, twist of the winglet within Table 4.",
            "- **Optimiser**: GCMMA with implicit-differentiation gradients, for three winglets: morphing (minimum "
            f"drag at every point), fixed \"flight\" (minimum E), fixed \"cruise\" (minimum drag at point {cruise}).",
            "- **Energy measures**: flight drag energy E = Σ_k w_k D_k (trapezoid weights along the distance "
            "flown); actuation energy of the morphing winglet per mechanism and transition (straight at "
            "take-off and landing, the three angles linear and simultaneous between points).", "",
            "## Decisions", "", "From ATR42.md section 4:", "",
            *[f"{i}. {d.format(**fill)}" for i, d in enumerate(DECISIONS, 1)], "",
            "Taken by the study beyond ATR42.md:", "",
            *([f"- {d}" for d in results["decisions"]] or ["- none recorded"])]


def _headline(results, energy, rel):
    """Whether morphing saves more flight drag energy than both fixed winglets, and by how much."""
    best = min(("fixed_flight", "fixed_cruise"), key=energy.get)
    beats = all(energy["morphing"] < energy[c] for c in ("fixed_flight", "fixed_cruise"))
    ratio = _ratio(rel["morphing"], rel[best])
    drag = {c: results["cases"][c]["drag"] for c in WINGLETS}
    worse = [k + 1 for k, d in enumerate(drag["morphing"])
             if d > min(drag["fixed_flight"][k], drag["fixed_cruise"][k]) * (1 + 1e-9)]
    n = len(drag["morphing"])
    return ["## Does the morphing winglet pay?", "",
            f"**{'Yes' if beats else 'No'}.** Flight drag energy: morphing {num(energy['morphing'])} N m "
            f"({pct(rel['morphing'])} against the original wing's {num(energy['original'])} N m), fixed \"flight\" "
            f"{num(energy['fixed_flight'])} N m ({pct(rel['fixed_flight'])}), fixed \"cruise\" "
            f"{num(energy['fixed_cruise'])} N m ({pct(rel['fixed_cruise'])}); paper −3.5 %, −1.6 %, −1.6 %. "
            f"Against the better fixed winglet ({LABELS[best]}) morphing saves {num(energy[best] - energy['morphing'])}"
            f" N m more, {100 * (rel[best] - rel['morphing']):.2f} percentage points of the original's energy; "
            f"its saving is {num(ratio) if ratio is not None else 'undefined (the fixed winglet saves nothing)'}"
            " times the fixed winglet's (paper: 3.5/1.6 ≈ 2.2).", "",
            f"Point by point the morphing drag is at most both fixed winglets' drag at {n - len(worse)} of {n} "
            f"points" + (f"; above it at points {', '.join(map(str, worse))}." if worse else ".")]


def _tables(results, energy, rel):
    """The paper's Tables 3-5 beside ours."""
    w, cases = results["wing"], results["cases"]
    table3 = [("Wing span (m)", "span"), ("Wing area (m²)", "area"), ("Aspect ratio", "aspect_ratio"),
              ("Root chord (m)", "root_chord"), ("Tip chord (m)", "tip_chord"),
              ("Winglet length (m)", "winglet_length"), ("Winglet planform (m²)", "winglet_area"),
              ("Beam elements per side", "elements")]
    table4 = []
    for i, a in enumerate(ANGLES):
        morph = [angles[i] for angles in cases["morphing"]["angles"]]
        table4.append((a, num(-PAPER_BOUNDS[a]), num(PAPER_BOUNDS[a]), num(cases["fixed_flight"]["angles"][0][i]),
                       num(cases["fixed_cruise"]["angles"][0][i]), f"{num(min(morph))} … {num(max(morph))}"))
    table5 = [(LABELS["original"] + "¹", num(PAPER_ENERGY["original"]), "—", "—", num(energy["original"]), "—")]
    for c in ("morphing", "fixed_cruise", "fixed_flight"):
        table5.append((LABELS[c], num(PAPER_ENERGY[c]), pct(PAPER_RELATIVE[c]),
                       pct(PAPER_ENERGY[c] / PAPER_ENERGY["original"] - 1), num(energy[c]), pct(rel[c])))
    ratios = [f"{LABELS[c].lower()} {num(_ratio(rel['morphing'], rel[c]))}" for c in ("fixed_flight", "fixed_cruise")]
    return ["## Table 3: wing data", "",
            *_md(("Quantity", "Paper", "Ours"), [(q, num(PAPER_WING.get(k), 4), num(w[k], 4)) for q, k in table3]),
            "", f"The paper's span and area give b²/S = {PAPER_WING['span'] ** 2 / PAPER_WING['area']:.2f}, "
            "not its 11.10.", "",
            "## Table 4: design-variable bounds and the optima (deg)", "",
            *_md(("Design variable", "Lower", "Upper", "Fixed flight", "Fixed cruise", "Morphing range"), table4), "",
            "## Table 5: flight drag energy", "",
            *_md(("Wing case", "Paper E (N m)", "Paper relative", "Paper E / E_orig − 1", "Ours E (N m)",
                  "Ours relative"), table5), "", FOOTNOTE, "",
            f"Ratio of savings morphing/fixed: ours against the {' and the '.join(ratios)}; paper 3.5/1.6 ≈ 2.2."]


def _share(fraction):
    """A share as an unsigned percentage, e.g. 0.44 -> '44.0 %'; None -> '—'."""
    return "—" if fraction is None else f"{100.0 * fraction:.3g} %"


def _table6(results, energy):
    """The paper's Table 6 beside our three measures, the skin-stiffness shares of section 9.4."""
    act, skins = results["actuation"], ("shear_with_skin", "shear_with_skin_paper")
    rows = []
    for m in MECHANISMS:
        label = m.replace("_", " ")
        if m in skins:
            label = f"shear with skin, k = {num(act[m]['skin_stiffness'])} N m/rad" + (
                " (paper-fit, sensitivity)" if m.endswith("paper") else "")
        rows.append((label, num(PAPER_ACTUATION.get(m.replace("_paper", ""))), num(act[m]["total_work"]),
                     num(act[m]["total_clipped"]), num(act[m]["total_energy"])))
    best = min(("fixed_flight", "fixed_cruise"), key=energy.get)
    gap = energy[best] - energy["morphing"]
    share = {m: act[m]["total_energy"] / gap if gap > 0 else None for m in skins}
    back = {m: descent_shear_back(results, m) for m in skins}
    total = sum(act[m]["total_energy"] for m in ("fold", "shear", "twist"))
    return ["## Table 6: actuation energy of the morphing winglet (N m, summed over the transitions)", "",
            *_md(("Mechanism", "Paper", "Net work", "Clipped per transition", "Non-regenerative"), rows), "",
            "The paper gives one number per mechanism without naming its measure. The non-regenerative shear "
            f"energy with skin stiffness is {_share(share[skins[0]])} of the drag-energy gap between morphing and "
            f"the better fixed winglet ({num(gap)} N m), {_share(share[skins[1]])} with the paper-fit k (paper: 5 %). "
            f"Of it, {_share(back[skins[0]])} ({_share(back[skins[1]])} with the paper-fit k) is spent shearing back "
            "(|shear| falling) on the transitions into descent points and to landing from one (paper: 44 %). "
            f"Fold + shear + twist without skin need {num(total)} N m, {_share(total / gap if gap > 0 else None)} "
            "of that gap."]


def _angles(results):
    """The fixed winglets' angles and the morphing schedule beside the paper's section 9.3, checked one by one."""
    cases, mission, n = results["cases"], results["mission"], len(results["mission"])
    energy, rel = relative(results)
    fixed = {c: cases[c]["angles"][0] for c in ("fixed_flight", "fixed_cruise")}
    morph = cases["morphing"]["angles"]
    heavy = max(range(n), key=lambda k: mission[k]["mass"])
    light = min(range(n), key=lambda k: mission[k]["mass"])
    active = set(active_points(results, "morphing"))
    descent = {k + 1 for k in range(n) if phase(mission[k]) == "descent"}
    other = set(range(1, n + 1)) - descent
    share_other = len(active & other) / len(other) if other else 0.0
    share_descent = len(active & descent) / len(descent) if descent else 0.0
    yes = {True: "yes", False: "no"}

    def fixed_row(statement, i, lo, hi):  # both fixed winglets' angle i within [lo, hi] deg, 0.5 deg slack
        ours = f"flight {num(fixed['fixed_flight'][i])}°, cruise {num(fixed['fixed_cruise'][i])}°"
        return statement, ours, yes[all(lo - 0.5 <= a[i] <= hi + 0.5 for a in fixed.values())]

    gap = abs(rel["fixed_flight"] - rel["fixed_cruise"])
    rows = [("morphing beats both fixed winglets",
             f"E {pct(rel['morphing'])} against {pct(rel['fixed_flight'])} and {pct(rel['fixed_cruise'])}",
             yes[energy["morphing"] < min(energy["fixed_flight"], energy["fixed_cruise"])]),
            ("the two fixed ones barely differ", f"{100 * gap:.2f} points apart", yes[gap < 0.005] + " (< 0.5 points)"),
            fixed_row("fixed: fold 45–60° down (−60…−45° here)", 0, -60.0, -45.0),
            fixed_row("fixed: shear 60°, to its bound (+60° here)", 1, 60.0, 60.0),
            fixed_row("fixed: twist about 10–15° washout (−15…−10° here)", 2, -15.0, -10.0),
            ("morphing folds down and washes out when heavy",
             f"point {heavy + 1}: fold {num(morph[heavy][0])}°, twist {num(morph[heavy][2])}°",
             yes[morph[heavy][0] < 0 and morph[heavy][2] < 0]),
            ("extends toward 0° fold as weight falls",
             f"heaviest point {heavy + 1} → lightest {light + 1}: "
             f"fold {num(morph[heavy][0])}° → {num(morph[light][0])}°",
             yes[abs(morph[light][0]) < abs(morph[heavy][0])]),
            ("keeps the RBM near its bound for much of the flight except in descent",
             f"bound active at {share_other:.0%} of the other points, {share_descent:.0%} of the descent points",
             yes[share_other >= 0.5 and share_descent < share_other])]
    return ["## Angles beside the paper's section 9.3", "", f"> {PAPER_93}", "",
            "Signs here: fold + = up, shear + = sweep back, twist + = nose up (DESIGN.md).", "",
            *_md(("Paper", "Ours", "Agrees"), rows)]


def _rbm(results):
    """Where the RBM bound is active (rbm >= RBM_ACTIVE rbm_allow), per case."""
    lines = ["## Where the RBM bound is active", "",
             f"Points with dive RBM ≥ {RBM_ACTIVE} × RBM_allow ({num(results['rbm_allow'])} N m):", ""]
    for c in CASES:
        points = active_points(results, c)
        peak = max(results["cases"][c]["rbm"]) / results["rbm_allow"]
        lines.append(f"- {LABELS[c]}: {', '.join(map(str, points)) or 'none'} (largest RBM/bound {peak:.3f})")
    return lines


def _per_point(results):
    """Per-point tables: mission, drag, RBM, cl ranges, morphing angles with KKT residual and starts."""
    mission, cases, n, allow = results["mission"], results["cases"], len(results["mission"]), results["rbm_allow"]
    pts = [(k + 1, mission[k]["phase"]) for k in range(n)]
    d0 = cases["original"]["drag"]

    def cl(c, k, dive=""):
        return f"{cases[c]['cl_min' + dive][k]:.2f} … {cases[c]['cl_max' + dive][k]:.2f}"

    def rbm(c, k):
        ratio = cases[c]["rbm"][k] / allow
        return f"**{ratio:.3f}**" if ratio >= RBM_ACTIVE else f"{ratio:.3f}"

    starts, kkt = cases["morphing"]["starts"], cases["morphing"]["kkt"]
    return ["## Per flight point", "", "### Mission", "",
            *_md(("#", "Phase", "h (m)", "EAS (m/s)", "TAS (m/s)", "Mach", "Mass (kg)", "V_D EAS (m/s)",
                  "V_D TAS (m/s)", "M_D", "Distance (km)", "Weight w_k (km)"),
                 [(*p, num(m["altitude"], 4), num(m["eas"]), num(m["tas"]), num(m["mach"]), num(m["mass"], 5),
                   num(m["dive_eas"]), num(m["dive_tas"]), num(m["dive_mach"]), num(m["distance"] / 1e3),
                   num(results["weights"][k] / 1e3)) for k, (p, m) in enumerate(zip(pts, mission))]), "",
            "### 1 g drag (N) and its change against the original wing", "",
            *_md(("#", "Phase", "Original", *[q + c.replace("_", " ") for c in WINGLETS for q in ("", "Δ ")]),
                 [(*p, num(d0[k], 4), *[v for c in WINGLETS for v in (num(cases[c]["drag"][k], 4),
                                                                    pct(cases[c]["drag"][k] / d0[k] - 1))])
                  for k, p in enumerate(pts)]), "",
            f"### Dive RBM / RBM_allow ({num(allow)} N m; bold: active, ≥ {RBM_ACTIVE})", "",
            *_md(("#", "Phase", "Original RBM (N m)", *[LABELS[c] for c in CASES]),
                 [(*p, num(cases["original"]["rbm"][k], 4), *[rbm(c, k) for c in CASES]) for k, p in enumerate(pts)]),
            "", "### Panel cl range, 1 g (2.5 g dive)", "",
            *_md(("#", "Phase", *[LABELS[c] for c in CASES]),
                 [(*p, *[f"{cl(c, k)} ({cl(c, k, '_dive')})" for c in CASES]) for k, p in enumerate(pts)]), "",
            "### Morphing winglet: angles (deg), KKT residual, and the drag (N) from each start", "",
            *_md(("#", "Phase", "Fold", "Shear", "Twist", "KKT", "Start straight", "Start previous",
                  "Start fixed flight", "Chosen"),
                 [(*p, *[num(a) for a in cases["morphing"]["angles"][k]], num(kkt[k], 2),
                   *[num(starts[k][s], 5) for s in START_KEYS[:3]], starts[k]["chosen"])
                  for k, p in enumerate(pts)]), "",
            f"Fixed winglets' KKT residual: flight {num(cases['fixed_flight']['kkt'], 2)}, "
            f"cruise {num(cases['fixed_cruise']['kkt'], 2)}; a start that failed shows —."]


def _sensitivity(results):
    """The per-point RBM bound variant: each winglet's dive RBM against 1.025 x the original's at that point."""
    cases, per = results["cases"], results["rbm_allow_per_point"]
    over = {c: [k + 1 for k, m in enumerate(cases[c]["rbm"]) if m > per[k] * (1 + 1e-9)] for c in WINGLETS}
    return ["## Sensitivity: the per-point RBM bound", "",
            "The variant bounds each point's dive RBM by 1.025 × the original wing's RBM at that point; the "
            "optima above, found with the absolute bound, are checked against it (RBM / per-point bound; > 1 "
            "would violate it).", "",
            *_md(("#", "Phase", "Original RBM (N m)", "Per-point bound (N m)", *[LABELS[c] for c in WINGLETS]),
                 [(k + 1, m["phase"], num(cases["original"]["rbm"][k], 4), num(per[k], 4),
                   *[f"{cases[c]['rbm'][k] / per[k]:.3f}" for c in WINGLETS])
                  for k, m in enumerate(results["mission"])]),
            "", *[f"- {LABELS[c]}: above the per-point bound at "
                  f"{'points ' + ', '.join(map(str, over[c])) if over[c] else 'no point'}" for c in WINGLETS]]


def _closing(results):
    """The study's discussion verbatim, the figures, the timing."""
    t = results["timing"]
    return ["## Discussion", "", *[p for paragraph in results["discussion"] for p in (paragraph, "")],
            "## Figures", "", *[f"- Fig. {i}: [{caption}](figures/{name})" for i, (name, caption) in FIGURES.items()],
            "", "## Timing", "",
            f"Total {num(t['total_s'])} s ({num(t['total_s'] / 60)} min), compilation included"
            f"{' (resumed: the pieces done before are not counted)' if t.get('resumed') else ''};"
            f" {t['machine']}{' (--quick)' if results['quick'] else ''}.", "",
            *_md(["piece", "time (s)"], [[name, num(v)] for name, v in t["pieces"].items()])]


def write_report(results, directory):
    """Write report.md and the CSV files of a `morphjax winglet` run into `directory`; return their paths.

    `results` follows notes/winglet_results_schema.md (checked first by `check_results`). Energies in N m,
    drag in N, moments in N m, angles in deg. The figures are written separately (`winglet_plots`).
    """
    check_results(results)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    energy, rel = relative(results)
    sections = [_computed(results), _headline(results, energy, rel), _tables(results, energy, rel),
                _table6(results, energy), _angles(results), _rbm(results), _per_point(results), _sensitivity(results),
                _closing(results)]
    report = "\n\n".join("\n".join(lines) for lines in sections) + "\n"
    return [write_text(directory / "report.md", report), *_csv_files(results, directory)]
