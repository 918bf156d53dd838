"""The HALE wing built in OpenAeroStruct (OAS), as an OpenMDAO problem (REFERENCES.md E1, DESIGN.md section 7).

Rectangular, half span 16 m, chord 1 m, no sweep, dihedral or taper, symmetric half model with
``n_panels_half`` uniform spanwise panels (= tube beam elements) and one chordwise panel (``num_x = 2``), spar
at 50% chord, 25 m/s, rho 0.0889, alpha 2 deg, no viscous / wave drag, no structural weight relief, no fuel or
point masses (so no gravity at all); the tube that matches its stiffnesses: `oas_wing`.

- ``available()``: whether openaerostruct (and openmdao) can be imported;
- ``hale_problem(...)``: a set-up aerostructural ``Problem`` (trimmed with a ``BalanceComp``);
- ``vlm_problem(...)``: the aero-only (rigid wing) problem on the same mesh;
- ``reset_states(prob)``: back to the undeformed, unloaded state; ``results(prob)``: lift, CL, tip, ...

Every function other than ``available`` raises ``ImportError`` with an install hint when OAS is missing.
"""

import numpy as np

from oas_wing import ALPHA_DEG, CHORD, DENSITY, EI_EDGE, HALF_SPAN, RADIUS, S_REF, SPEED, THICKNESS, hale_mesh, \
    tube_properties

SURFACE_NAME = "wing"
POINT = "AS_point_0"
# promoted / absolute output names in the problem hale_problem builds
CL = f"{POINT}.CL"                       # total CL on the fixed reference area 2 * 16 * 1 = 32 m^2
CD = f"{POINT}.CD"
LIFT = f"{POINT}.{SURFACE_NAME}_perf.L"  # whole-wing lift (OAS doubles the half model), N
FAILURE = f"{POINT}.{SURFACE_NAME}_perf.failure"
FUELBURN = f"{POINT}.fuelburn"
DISP = f"{POINT}.coupled.{SURFACE_NAME}.disp"  # (n + 1, 6): ux uy uz rx ry rz; node 0 = tip (y = -16)
TIP = "tip.disp"                          # the tip node's 6 displacements, a copy of DISP[0]
TWIST_CP = f"{SURFACE_NAME}.twist_cp"
THICKNESS_CP = f"{SURFACE_NAME}.thickness_cp"

INSTALL_HINT = ("openaerostruct is not installed: `.venv/bin/pip install openaerostruct` "
                "(or `.venv/bin/pip install -e '.[openaerostruct]'`)")
ABSENT = "OpenAeroStruct is not installed (`pip install -e '.[openaerostruct]'`): morphjax only, no ratios."


def available():
    """True when openaerostruct and openmdao import."""
    try:
        import openaerostruct  # noqa: F401
        import openmdao.api  # noqa: F401
    except ImportError:
        return False
    return True


def require():
    """openmdao.api, or an ImportError with the install hint."""
    if not available():
        raise ImportError(INSTALL_HINT)
    import openmdao.api as om
    return om


def _surface(n_panels_half, radius, thickness, n_twist_cp, n_thickness_cp, with_struct=True):
    props = tube_properties(radius, thickness)
    surface = {
        "name": SURFACE_NAME,
        "symmetry": True,
        "S_ref_type": "wetted",          # the total CL uses the fixed S_ref_total (user_specified_Sref)
        "mesh": hale_mesh(n_panels_half),
        "twist_cp": np.zeros(n_twist_cp),
        "CL0": 0.0,
        "CD0": 0.0,
        "k_lam": 0.05,
        "t_over_c_cp": np.array([0.12]),
        "c_max_t": 0.303,
        "with_viscous": False,
        "with_wave": False,
    }
    if with_struct:
        surface.update({
            "fem_model_type": "tube",
            "E": props["E"],
            "G": props["G"],
            "yield": 500.0e6,
            "safety_factor": 1.0,
            "mrho": 1600.0,               # only enters structural_mass (fuelburn); no weight relief
            "fem_origin": 0.5,            # beam at half chord
            "wing_weight_ratio": 1.0,
            "struct_weight_relief": False,
            "distributed_fuel_weight": False,
            "exact_failure_constraint": False,
            "thickness_cp": np.full(n_thickness_cp, thickness),
            "radius_cp": np.full(2, radius),
        })
    return surface, props


def _flight_vars(om, alpha_deg, trimmed):
    ivc = om.IndepVarComp()
    ivc.add_output("v", val=SPEED, units="m/s")
    if not trimmed:
        ivc.add_output("alpha", val=alpha_deg, units="deg")
    ivc.add_output("beta", val=0.0, units="deg")
    ivc.add_output("Mach_number", val=SPEED / 295.1)       # unused (incompressible, no wave drag)
    ivc.add_output("re", val=DENSITY * SPEED / 1.42e-5, units="1/m")  # unused (no viscous drag)
    ivc.add_output("rho", val=DENSITY, units="kg/m**3")
    ivc.add_output("CT", val=9.80665 * 17.0e-6, units="1/s")  # Breguet inputs: only for fuelburn
    ivc.add_output("R", val=1.0e6, units="m")
    ivc.add_output("W0", val=0.0, units="kg")
    ivc.add_output("speed_of_sound", val=295.1, units="m/s")
    ivc.add_output("load_factor", val=1.0)
    ivc.add_output("empty_cg", val=np.zeros(3), units="m")
    ivc.add_output("cg", val=np.zeros(3), units="m")
    ivc.add_output("S_ref_total", val=S_REF, units="m**2")
    return ivc


def _tip_component(om, n_nodes):
    class TipDisp(om.ExplicitComponent):
        """Copy of the tip node's 6 displacements (so that totals can be taken of them alone)."""

        def setup(self):
            self.add_input("disp_all", shape=(n_nodes, 6), units="m")
            self.add_output("disp", shape=6, units="m")
            self.declare_partials("disp", "disp_all", rows=np.arange(6), cols=np.arange(6), val=1.0)

        def compute(self, inputs, outputs):
            outputs["disp"] = inputs["disp_all"][0]

    return TipDisp()


def hale_problem(n_panels_half=20, trimmed=False, weight=None, alpha_deg=ALPHA_DEG, radius=RADIUS,
                 thickness=THICKNESS, solver="nlbgs", n_twist_cp=3, n_thickness_cp=2, atol=1e-7,
                 trim_atol=1e-8, alpha_guess_deg=1.0, trim_solver="newton"):
    """An OpenAeroStruct aerostructural ``Problem`` of the HALE wing, set up and ``final_setup`` done.

    ``solver``: the coupled group's nonlinear solver, ``"nlbgs"`` (OAS's default: NonlinearBlockGS with
    Aitken, atol 1e-7, rtol 1e-30) or ``"newton"`` (NewtonSolver, solve_subsystems=False, DirectSolver,
    same atol). ``trimmed=False``: alpha is the input ``alpha`` (deg, default 2). ``trimmed=True``: an
    OpenMDAO ``BalanceComp`` "trim" makes alpha an implicit output with residual (L - W) / W, where L is
    the whole-wing lift and W = ``weight`` (N, whole aircraft; required), started from alpha =
    ``alpha_guess_deg`` (not 0: at zero lift OAS's Breguet fuel burn is 0/0 = NaN, which the Newton
    residual norm of the group would see); a group "trim_group" holding the
    aerostructural point and the balance is converged by ``trim_solver``: ``"newton"`` (NewtonSolver,
    solve_subsystems=True: the inner coupled solver converges at every Newton iteration; DirectSolver on
    the assembled CSC Jacobian of the whole group, atol ``trim_atol`` on the group's residual norm) or
    ``"broyden"`` (BroydenSolver with state_vars=["alpha"]: one linearisation for the initial 1x1
    inverse Jacobian, then secant updates; the subsystems are converged at every iteration).
    Design inputs: ``wing.twist_cp`` (n_twist_cp, deg), ``wing.thickness_cp`` (n_thickness_cp, m; the
    tube wall), ``wing.radius_cp`` (2, m) and, untrimmed, ``alpha``; trimmed, ``W`` (N). B-spline control
    points run from the tip (index 0) to the root; twist rotates sections about the quarter chord; E and
    G are fixed, so thickness/radius changes change EI and GJ.
    The problem carries ``prob.oas_meta`` (a dict: tube properties, case, names of the coupled outputs).
    """
    om = require()
    from openaerostruct.integration.aerostruct_groups import AerostructGeometry, AerostructPoint

    if trimmed and weight is None:
        raise ValueError("trimmed=True needs weight (N, whole aircraft)")
    surface, props = _surface(n_panels_half, radius, thickness, n_twist_cp, n_thickness_cp)
    name = SURFACE_NAME
    prob = om.Problem(reports=False)
    model = prob.model
    model.add_subsystem("prob_vars", _flight_vars(om, alpha_deg, trimmed), promotes=["*"])
    model.add_subsystem(name, AerostructGeometry(surface=surface))

    point = AerostructPoint(surfaces=[surface], user_specified_Sref=True)
    point_prom = ["v", "alpha", "beta", "Mach_number", "re", "rho", "CT", "R", "W0", "speed_of_sound",
                  "empty_cg", "load_factor", "S_ref_total"]
    if trimmed:
        tg = model.add_subsystem("trim_group", om.Group(), promotes=["*"])
        tg.add_subsystem(POINT, point, promotes_inputs=point_prom)
        bal = om.BalanceComp()
        bal.add_balance("alpha", val=0.0, units="deg", lhs_name="L", rhs_name="W", rhs_val=weight,
                        use_mult=False, normalize=True, eq_units="N")
        tg.add_subsystem("trim", bal, promotes_outputs=["alpha"], promotes_inputs=["W"])
        tg.connect(LIFT, "trim.L")
        model.set_input_defaults("W", val=weight, units="N")
        if trim_solver == "newton":
            tsol = om.NewtonSolver(solve_subsystems=True, maxiter=30, atol=trim_atol, rtol=1e-30,
                                   iprint=-1, err_on_non_converge=True)
            tsol.options["max_sub_solves"] = 100
        elif trim_solver == "broyden":
            tsol = om.BroydenSolver(state_vars=["alpha"], compute_jacobian=True, maxiter=30,
                                    atol=trim_atol, rtol=1e-30, iprint=-1, err_on_non_converge=True)
        else:
            raise ValueError(f"trim_solver must be 'newton' or 'broyden', not {trim_solver!r}")
        tg.nonlinear_solver = tsol
        tg.linear_solver = om.DirectSolver(assemble_jac=True)
        tg.options["assembled_jac_type"] = "csc"
    else:
        model.add_subsystem(POINT, point, promotes_inputs=point_prom)

    com = f"{POINT}.{name}_perf"
    model.connect(f"{name}.local_stiff_transformed", f"{POINT}.coupled.{name}.local_stiff_transformed")
    model.connect(f"{name}.nodes", f"{POINT}.coupled.{name}.nodes")
    model.connect(f"{name}.mesh", f"{POINT}.coupled.{name}.mesh")
    model.connect(f"{name}.radius", f"{com}.radius")
    model.connect(f"{name}.thickness", f"{com}.thickness")
    model.connect(f"{name}.nodes", f"{com}.nodes")
    model.connect(f"{name}.cg_location", f"{POINT}.total_perf.{name}_cg_location")
    model.connect(f"{name}.structural_mass", f"{POINT}.total_perf.{name}_structural_mass")
    model.connect(f"{name}.t_over_c", f"{com}.t_over_c")
    model.add_subsystem("tip", _tip_component(om, n_panels_half + 1))
    model.connect(DISP, "tip.disp_all")

    prob.setup(mode="auto", check=False)
    coupled = getattr(getattr(model, "trim_group", model), POINT).coupled
    if solver == "newton":
        nl = om.NewtonSolver(solve_subsystems=False, maxiter=30, atol=atol, rtol=1e-30, iprint=-1,
                             err_on_non_converge=True)
        coupled.nonlinear_solver = nl
        coupled.linear_solver = om.DirectSolver(assemble_jac=True)
    elif solver == "nlbgs":
        coupled.nonlinear_solver.options["iprint"] = -1
        coupled.nonlinear_solver.options["atol"] = atol
    else:
        raise ValueError(f"solver must be 'nlbgs' or 'newton', not {solver!r}")
    prob.final_setup()

    outs = model.list_outputs(out_stream=None, prom_name=False, return_format="dict")
    prefix = coupled.pathname + "."
    coupled_outputs = sorted(n for n in outs if n.startswith(prefix))
    prob.oas_meta = {
        "case": "Patil-Hodges HALE wing (REFERENCES.md E1), OpenAeroStruct tube model",
        "n_panels_half": n_panels_half, "num_x": 2, "trimmed": trimmed, "weight_N": weight,
        "alpha_deg": None if trimmed else alpha_deg, "solver": solver, "atol": atol,
        "trim_solver": trim_solver if trimmed else None, "trim_atol": trim_atol if trimmed else None,
        "v": SPEED, "rho": DENSITY, "half_span": HALF_SPAN, "chord": CHORD, "S_ref_total": S_REF,
        "tube": props, "EI_edge_paper": EI_EDGE,
        "coupled_path": coupled.pathname, "coupled_outputs": coupled_outputs,
        "coupled_size": int(sum(np.size(prob.get_val(n)) for n in coupled_outputs)),
        "alpha_guess_deg": alpha_guess_deg if trimmed else None,
    }
    prob._oas_coupled = coupled
    prob._oas_trim_group = getattr(model, "trim_group", None)
    _snapshot_zero_state(prob, om)
    return prob


# outputs of the coupled group that are zero at the undeformed, unloaded state
_STATE_SUFFIXES = ("forces", "disp", "disp_aug", "total_loads", "loads", "circulations",
                   "horseshoe_circulations", "force_pts_velocities", "panel_forces", "sec_forces",
                   "mesh_point_forces")


def _is_state(name):
    last = name.rsplit(".", 1)[-1]
    return any(last == s or last.endswith("_" + s) for s in _STATE_SUFFIXES)


def _snapshot_zero_state(prob, om):
    """Store the coupled outputs of the undeformed, unloaded wing (``reset_states`` restores them).

    One block Gauss-Seidel pass from zero loads gives disp = 0 and every geometric quantity of the
    coupled group (deformed mesh, normals, influence matrices) at the undeformed shape; the loads,
    circulations, forces and displacements are then set to zero. NLBGS started there is the same as
    started from zero loads; a Newton solver gets a consistent (NaN-free) starting point.
    """
    coupled = prob._oas_coupled
    tg = prob._oas_trim_group
    solvers = [coupled.nonlinear_solver] + ([tg.nonlinear_solver] if tg is not None else [])
    saved = [dict(s.options.items()) for s in solvers]
    for s in solvers:          # one pass through the subsystems, no convergence test
        s.options["err_on_non_converge"] = False
        s.options["iprint"] = -1
        if isinstance(s, om.NewtonSolver):
            s.options["maxiter"] = 0
            s.options["solve_subsystems"] = True
            s.options["max_sub_solves"] = max(1, s.options["max_sub_solves"])
        else:
            s.options["maxiter"] = 1
    if tg is not None:
        prob.set_val("alpha", prob.oas_meta["alpha_guess_deg"], units="deg")
    for n in prob.oas_meta["coupled_outputs"]:
        if _is_state(n):
            prob.set_val(n, 0.0)
    try:
        prob.run_model()
    finally:
        for s, opts in zip(solvers, saved):
            for k, v in opts.items():
                if k in ("maxiter", "err_on_non_converge", "iprint", "solve_subsystems", "max_sub_solves"):
                    s.options[k] = v
    snap = {}
    for n in prob.oas_meta["coupled_outputs"]:
        snap[n] = np.zeros_like(prob.get_val(n)) if _is_state(n) else np.array(prob.get_val(n))
    prob._oas_zero_state = snap
    prob.oas_meta["zeroed_outputs"] = sorted(n for n in snap if _is_state(n))


def reset_states(prob):
    """Put the coupled group back at the undeformed, unloaded state (and, trimmed, alpha at its guess).

    Displacements, loads, forces and circulations are zero; geometric outputs are the undeformed ones.
    """
    for n, v in prob._oas_zero_state.items():
        prob.set_val(n, v)
    if prob.oas_meta["trimmed"]:
        prob.set_val("alpha", prob.oas_meta["alpha_guess_deg"], units="deg")


def results(prob):
    """OAS results at the current state: lift, CL, CD, tip displacements (m, deg), failure."""
    tip = np.asarray(prob.get_val(TIP)).copy()
    return {
        "alpha_deg": float(prob.get_val("alpha", units="deg")[0]),
        "L_N": float(prob.get_val(LIFT, units="N")[0]),
        "CL": float(prob.get_val(CL)[0]),
        "CD": float(prob.get_val(CD)[0]),
        "tip_dx_m": float(tip[0]),
        "tip_dy_m": float(tip[1]),
        "tip_dz_m": float(tip[2]),
        "tip_twist_deg": float(np.degrees(tip[4])),  # rotation about +y: nose up positive
        "tip_z_m": float(tip[2]),
        "tip_y_m": float(HALF_SPAN - tip[1]),       # |y| of the tip node (linear beam: ~16)
        "failure": float(prob.get_val(FAILURE)[0]),
    }


def vlm_problem(n_panels_half=20, alpha_deg=ALPHA_DEG):
    """An OAS aero-only (rigid wing) ``Problem`` on the same mesh, set up."""
    om = require()
    from openaerostruct.geometry.geometry_group import Geometry
    from openaerostruct.aerodynamics.aero_groups import AeroPoint

    surface, _ = _surface(n_panels_half, RADIUS, THICKNESS, 3, 2, with_struct=False)
    name, point = SURFACE_NAME, "aero_point_0"
    prob = om.Problem(reports=False)
    prob.model.add_subsystem("prob_vars", _flight_vars(om, alpha_deg, False), promotes=["*"])
    prob.model.add_subsystem(name, Geometry(surface=surface))
    prob.model.add_subsystem(point, AeroPoint(surfaces=[surface], user_specified_Sref=True),
                             promotes_inputs=["v", "alpha", "beta", "Mach_number", "re", "rho", "cg",
                                              "S_ref_total"])
    prob.model.connect(f"{name}.mesh", f"{point}.{name}.def_mesh")
    prob.model.connect(f"{name}.mesh", f"{point}.aero_states.{name}_def_mesh")
    prob.model.connect(f"{name}.t_over_c", f"{point}.{name}_perf.t_over_c")
    prob.setup(check=False)
    prob.final_setup()
    return prob


