"""`morphjax validate`: run the reference cases, print computed vs reference, write plots and tables."""

import math
from dataclasses import replace
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from morphjax import equilibrium
from morphjax.analysis import divergence_speed, linear_response
from morphjax.api import equilibrium_problem, pitch, solve_case, solver_options
from morphjax.case import load_case
from morphjax.io import write_json, write_text
from morphjax.model import build_model
from morphjax.plot import deformed_shapes, spanwise, xy
from morphjax.rotations import exp_so3
from morphjax.studies import beams, hale

__all__ = ["MORPHED_HALE", "beam_cases", "format_table", "hale_cases", "moment_cases", "morphed_hale_cases", "run"]


def _row(case, quantity, computed, reference, tolerance, scale=None):
    """A checked table row; the error is relative to `scale` (default: the reference value)."""
    error = abs(computed - reference) / (abs(reference) if scale is None else scale)
    return {"case": case, "quantity": quantity, "computed": float(computed), "reference": float(reference),
            "error": float(error), "tolerance": tolerance, "ok": bool(error <= tolerance)}


def _info(case, quantity, computed, reference=None):
    """A reported (unchecked) row, with the difference to a reference if there is one."""
    error = None if reference is None else float(abs(computed - reference) / abs(reference))
    return {"case": case, "quantity": quantity, "computed": float(computed),
            "reference": None if reference is None else float(reference), "error": error, "tolerance": None,
            "ok": None}


def beam_cases(outdir):
    """B1-B3 of REFERENCES.md; returns the table rows and writes deformed-shape plots."""
    rows, shapes = [], []
    for p, (u, w, theta) in beams.MATTIASSON.items():
        r = solve_case(beams.tip_load_case(p))
        x = np.array(r["nodes"]["position"])
        tip = np.array(r["tip"]["displacement"])
        name = f"B1 PL2/EI={p}"
        rows += [_row(name, "u/L", -tip[1], u, 5e-3), _row(name, "w/L", tip[2], w, 5e-3),
                 _row(name, "theta", r["nodes"]["rotation"][-1][0], theta, 5e-3)]
        shapes.append((f"P L²/EI = {p}", x, {"color": "C0", "alpha": 0.3 + 0.07 * p}))
    deformed_shapes(shapes, outdir / "B1_tip_load.png", "B1: cantilever, dead tip load (Mattiasson)")

    shapes = []
    for k in (1, 2, 3, 4):
        t = k * math.pi / 2
        r = solve_case(beams.tip_moment_case(t))
        x = np.array(r["nodes"]["position"])
        u, w, _ = beams.pure_bending(t)
        name = f"B2 ML/EI={k}pi/2"
        if k < 4:
            rows += [_row(name, "u/L", x[-1, 1] - 1.0, u, 5e-3), _row(name, "w/L", x[-1, 2], w, 5e-3)]
        else:  # the full circle: the tip is back at the root
            rows.append(_row(name, "|tip - root| / L", np.linalg.norm(x[-1] - x[0]), 0.0, 1e-2, scale=1.0))
        shapes.append((f"M L/EI = {k}π/2", x, {}))
    deformed_shapes(shapes, outdir / "B2_tip_moment.png", "B2: cantilever, tip moment (exact: circular arcs)")

    shapes = []
    for p, ref in beams.BEND45.items():
        r = solve_case(beams.bend45_case(p))
        tip = np.array(r["tip"]["position"])
        name = f"B3 P={p:g}"
        rows += [_row(name, f"tip {axis}", tip[i], ref[i], 1.5e-2) for i, axis in enumerate("xyz")]  # "about 1%"
        shapes.append((f"P = {p:g}", np.array(r["nodes"]["position"]), {}))
    x0 = np.array(beams.bend45_case(0)["segment"][0]["points"])
    shapes.insert(0, ("undeformed", x0, {"color": "k", "linestyle": "--"}))
    deformed_shapes(shapes, outdir / "B3_bend45.png", "B3: 45° bend (Simo & Vu-Quoc)", axes=(0, 2),
                    labels=("x", "z"))
    return rows


def _twist_along_span(result, model):
    """Nose-up pitch (deg) of the deformed chord at every node, minus the undeformed one."""
    R = np.asarray(exp_so3(jnp.asarray(result["nodes"]["rotation"])))
    c0 = np.asarray(model.sections.chord0[0, 0])
    c = R @ c0
    return np.degrees(pitch(c) - pitch(c0))


def hale_cases(outdir):
    """E1 of REFERENCES.md: the HALE wing at 25 m/s, 2 and 4 deg (16 elements; 32 and 64 for the panel
    convergence), tip deflection against speed, and the divergence speed."""
    rows, curves = [], []
    for alpha, tol in ((2.0, 0.03), (4.0, 0.04)):
        model = build_model(load_case(hale.case(alpha)))
        r = solve_case(hale.case(alpha))
        x = np.array(r["nodes"]["position"])
        y_ref, z_ref = hale.SHARPY_TIP[alpha]
        name = f"E1 {alpha:g} deg, 16 el."
        rows += [_row(name, "tip y (m) vs SHARPy", x[-1, 1], y_ref, tol),
                 _row(name, "tip z (m) vs SHARPy", x[-1, 2], z_ref, tol)]
        curves.append((f"{alpha:g} deg (morphjax)", x[:, 1], [x[:, 2], _twist_along_span(r, model)], {}))
        curves.append((f"{alpha:g} deg (SHARPy tip)", [y_ref], [[z_ref], None], {"marker": "o", "color": "k"}))
    case = load_case(hale.case(2.0))
    topology, config, params = equilibrium_problem(case, build_model(case))
    _, linear = linear_response(topology, replace(config, strip=True), params)
    twist = math.degrees(float(pitch(linear.R[-1] @ jnp.array([1.0, 0.0, 0.0]))))
    rows += [_row("E1 2 deg, linear strip theory (same code)", "tip z (m)", float(linear.x[-1, 2]),
                  hale.STRIP_TIP_DEFLECTION_2DEG, 5e-3),
             _row("E1 2 deg, linear strip theory (same code)", "tip twist (deg)", twist, hale.STRIP_TIP_TWIST_2DEG,
                  4e-2)]
    spanwise(curves, outdir / "E1_hale_span.png", "HALE wing, 25 m/s (paper Fig. 5)",
             ["vertical displacement (m)", "elastic twist (deg)"])

    for elements in (32, 64):  # one-panel lattice convergence (REFERENCES.md E1 note): reported, not judged
        r = solve_case(hale.case(2.0, elements=elements))
        rows.append(_info(f"E1 2 deg, {elements} el.", "tip z (m) vs SHARPy (panel convergence)",
                          r["tip"]["position"][2], hale.SHARPY_TIP[2.0][1]))

    speeds = np.arange(5.0, 36.0, 5.0)
    tips = [solve_case(hale.case(2.0, speed=float(v), steps=2))["tip"]["position"][2] for v in speeds]
    xy([("tip z, 2 deg", speeds, tips, {"marker": "o"})], outdir / "E1_hale_speed.png",
       "HALE wing: tip deflection against speed", "speed (m/s)", "tip z (m)")

    case = load_case(hale.case(0.0))
    topology, config, params = equilibrium_problem(case, build_model(case))
    v_d = float(divergence_speed(topology, config, params))
    v_strip = float(divergence_speed(topology, replace(config, strip=True), params))
    rows.append(_row("E1 divergence", "speed (m/s), vortex lattice", v_d, hale.DIVERGENCE_SPEED, 0.10))
    rows.append(_row("E1 divergence", "speed (m/s), strip theory (same code, a = 2 pi)", v_strip,
                     hale.DIVERGENCE_SPEED, 0.01))
    rows.append(_row("E1 divergence", "speed (m/s), strip closed form (a = 2 pi)", hale.strip_divergence_speed(),
                     hale.DIVERGENCE_SPEED, 0.01))
    return rows


def _hale_structure(extra=None, **changes):
    """The HALE wing as a structural case (no [flight]), 16 elements, optional extra segments."""
    case = hale.case(steps=4)
    case.pop("flight"), case.pop("aero")
    case["segment"] += extra or []
    return case | changes


def _stiff_in_bending(case):
    """The twist check of eq. 35 holds for a wing that twists without bending (the lever arm of the force
    about the element axis is 0.25 c cos phi only while the axis stays horizontal): bending stiffness x 1e4."""
    case["segment"][0] |= {"EI_flap": 1e4 * hale.EI_FLAP, "EI_edge": 1e4 * hale.EI_EDGE}
    return case


def _pitch_of_node(result, node):
    """Nose-up pitch (rad) of the streamwise chord carried by a node's rotation."""
    c = np.asarray(exp_so3(jnp.asarray(result["nodes"]["rotation"][node]))) @ np.array([1.0, 0.0, 0.0])
    return float(pitch(c))


def moment_cases(outdir):
    """E2 of REFERENCES.md (paper section 8, eqs. 33-35): actuation moments that hold the tip element of the
    HALE wing against a tip load, over the load range of paper Figs. 9-11, beside the analytic moments."""
    rows, curves = [], {}
    tip_arm = [{"start": [0.0, hale.HALF_SPAN, 0.0], "end": [-0.25 * hale.CHORD, hale.HALF_SPAN, 0.0], "elements": 1,
                "EA": 1e10, "GA_chord": 1e10, "GA_normal": 1e10, "GJ": 1e9, "EI_flap": 1e9, "EI_edge": 1e9}]
    setups = {
        "fold": (_hale_structure(fold=[{"node": 15, "angle": 0.0}]), 500.0, 2),
        "shear": (_hale_structure(shear=[{"elements": [15, 15], "angle": 0.0}]), 1e5, 0),
        "twist": (_stiff_in_bending(_hale_structure(tip_arm, twist=[{"elements": [15, 15], "angle": 0.0}])), 2500.0, 2),
    }
    for kind, (case, top_load, axis) in setups.items():
        loads, computed, analytic = np.linspace(0.0, top_load, 6)[1:], [], []
        for load in loads:
            force = [0.0, 0.0, 0.0]
            force[axis] = float(load)
            r = solve_case(case | {"load": [{"node": -1, "force": force}], "solver": {"energy_points": 1}})
            x = np.array(r["nodes"]["position"])
            computed.append(r["morphing"][kind][0]["moment"])
            # signed (DESIGN.md section 5): each load pushes its mechanism in the positive sense (up, aft, nose
            # up), so the actuator holds it with a negative moment
            if kind == "twist":  # eq. 35, phi the twist of the wing tip (node 16; the arm follows it)
                phi = _pitch_of_node(r, 16)
                analytic.append(-load * math.cos(phi) * 0.25 * hale.CHORD)
            else:  # eqs. 33-34: arm = L - dy of the tip element
                analytic.append(-load * (x[16, 1] - x[15, 1]))
        extent = {"fold": f"tip z / semi-span {x[16, 2] / hale.HALF_SPAN:.2f}",
                  "shear": f"tip x / semi-span {x[16, 0] / hale.HALF_SPAN:.2f}",
                  "twist": f"tip twist {_pitch_of_node(r, 16):.2f} rad"}[kind]
        worst = int(np.argmax(np.abs(np.subtract(computed, analytic)) / np.abs(analytic)))
        rows.append(_row(f"E2 {kind}, loads to {top_load:g} N ({extent}), worst at {loads[worst]:g} N",
                         f"{kind} moment (N m) vs eq. { {'fold': 33, 'shear': 34, 'twist': 35}[kind] }",
                         computed[worst], analytic[worst], 1e-2))
        curves[kind] = (loads, computed, analytic)
    for kind, (loads, computed, analytic) in curves.items():
        xy([("morphjax", loads, computed, {"marker": "o"}), ("analytic", loads, analytic, {"linestyle": "--"})],
           outdir / f"E2_{kind}_moment.png", f"{kind.capitalize()} moment validation (paper Fig. "
           f"{ {'fold': 9, 'shear': 10, 'twist': 11}[kind] })", "tip load (N)", "actuation moment (N m)")
    return rows


MORPHED_HALE = {  # paper Fig. 6: the outer 4 m of the HALE wing folded (10 m/s), or sheared and twisted (25 m/s)
    "folded 30 deg": ({"fold": [{"node": 12, "angle": 30.0}]}, 10.0),
    "sheared 20 deg + twisted -5 deg": ({"shear": [{"elements": [12, 15], "angle": 20.0}],
                                        "twist": [{"elements": [12, 15], "angle": -5.0}]}, 25.0),
}


def morphed_hale_cases(outdir):
    """Paper section 8: the morphed HALE wings at 2 deg (Figs. 6-8), each beside its linear-limit check: at
    1/100 of the dynamic pressure the deflection from the unloaded morphed shape equals the linearised one."""
    rows, curves = [], []
    for name, (mechanism, speed) in MORPHED_HALE.items():
        case = load_case(hale.case(2.0, speed=speed) | mechanism)
        model = build_model(case)
        topology, config, params = equilibrium_problem(case, model)
        options = solver_options(case)
        small = params._replace(flight=params.flight._replace(density=params.flight.density / 100))
        base, linear = linear_response(topology, config, small, options)
        nonlinear = equilibrium.solve(topology, config, small, options).state
        tip = topology.tip
        ratio = float((nonlinear.x[tip, 2] - base.x[tip, 2]) / (linear.x[tip, 2] - base.x[tip, 2]))
        rows.append(_row(f"HALE {name}, {speed:g} m/s, q/100", "tip dz nonlinear / linear", ratio, 1.0, 2e-4))
        r = solve_case(hale.case(2.0, speed=speed) | mechanism)
        x = np.array(r["nodes"]["position"])
        rows.append(_info(f"HALE {name}, {speed:g} m/s", "tip z (m)", x[-1, 2]))
        curves.append((f"{name}, {speed:g} m/s", x[:, 1], [x[:, 2], _twist_along_span(r, model)], {}))
    spanwise(curves, outdir / "E1_hale_morphed.png", "Morphed HALE wings, 2 deg (paper Figs. 6-8)",
             ["vertical position (m)", "twist, elastic + morphing (deg)"])
    return rows


def format_table(rows):
    """Markdown table of the validation rows."""
    lines = ["| case | quantity | computed | reference | error | tolerance | |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        reference = "-" if r["reference"] is None else f"{r['reference']:.5g}"
        error = "-" if r["error"] is None else f"{100 * r['error']:.3f}%"
        tolerance = "-" if r["tolerance"] is None else f"{100 * r['tolerance']:.2g}%"
        status = "info" if r["ok"] is None else ("ok" if r["ok"] else "FAIL")
        lines.append(f"| {r['case']} | {r['quantity']} | {r['computed']:.5g} | {reference} | {error} | {tolerance} "
                     f"| {status} |")
    return "\n".join(lines)


def run(outdir="validation"):
    """Run every validation case; write table.md, results.json and the plots to `outdir`."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = beam_cases(outdir) + hale_cases(outdir) + morphed_hale_cases(outdir) + moment_cases(outdir)
    table = format_table(rows)
    write_text(outdir / "table.md", table + "\n")
    write_json(outdir / "results.json", rows)
    return rows, table
