"""Static aeroelastic equilibrium and trim: REFERENCES.md E1 (HALE wing), exact Jacobian, failures."""

import json
import math
from dataclasses import replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from morphjax import equilibrium, solver
from morphjax.analysis import divergence_speed
from morphjax.api import equilibrium_problem, solve_case
from morphjax.case import load_case, to_toml
from morphjax.cli import main
from jacobian_blocks import block_errors, dof_sets
from morphjax.equilibrium import expand
from morphjax.model import build_model, undeformed_state
from morphjax.structure.assembly import update_state
from morphjax.studies import hale


@pytest.fixture(scope="module")
def untrimmed():
    case = load_case(hale.case(alpha=2.0))
    return equilibrium_problem(case, build_model(case))


@pytest.fixture(scope="module")
def trimmed():
    case = load_case(hale.case(alpha=2.0, weight=250.0))
    return equilibrium_problem(case, build_model(case))


def solve(problem, options=solver.Options(steps=1), **flight):
    topology, config, params = problem
    params = params._replace(flight=params.flight._replace(**flight)) if flight else params
    sol = equilibrium.solve(topology, config, params, options)
    assert bool(sol.status.converged), sol.status
    return sol


@pytest.mark.parametrize("alpha,tolerance", [(2.0, 0.03), (4.0, 0.04)])
def test_E1_hale_tip_against_sharpy(untrimmed, alpha, tolerance):
    """REFERENCES.md E1, 16 elements: tip (y, z) within 3% (2 deg) and 4% (4 deg) of SHARPy's. With the
    induced drag on the structure (default) measured (15.602, 3.314) and (14.876, 5.496) m: -0.4% and -0.2%
    in z; without it (``induced_drag_load = false``) (15.608, 3.290) and (14.908, 5.422), -1.1% and -1.6%."""
    sol = solve(untrimmed, alpha=jnp.radians(alpha))
    y, z = np.asarray(sol.state.x[-1, 1:])
    y_ref, z_ref = hale.SHARPY_TIP[alpha]
    assert abs(y - y_ref) <= tolerance * y_ref
    assert abs(z - z_ref) <= tolerance * z_ref


def test_E1_linear_strip_theory(untrimmed):
    """REFERENCES.md E1: the linear response (one exact Newton step from the undeformed wing) with 2-D strip
    theory is the linear strip theory of the reference, tip deflection 4.771 m and tip twist 2.069 deg at
    2 deg: within 0.5% (measured 4.758 m, -0.27%) and 4% (measured 2.005 deg, -3.1%: 16 elements near the
    torsional divergence amplify the discretisation of the twist)."""
    topology, config, params = untrimmed
    linear = linear_solution((topology, replace(config, strip=True), params), 1.0)
    assert float(linear.x[-1, 2]) == pytest.approx(hale.STRIP_TIP_DEFLECTION_2DEG, rel=5e-3)
    assert math.degrees(tip_twist(linear)) == pytest.approx(hale.STRIP_TIP_TWIST_2DEG, rel=4e-2)


def test_E1_panel_convergence(untrimmed):
    """REFERENCES.md E1 note: the one-panel lattice converges slowly, and away from SHARPy's tip height, with
    the panel count: at 8, 16, 32 elements the tip z falls monotonically, each step smaller than the one
    before (measured 3.411, 3.314, 3.246 m: steps 0.097, 0.067, ratio 1.44; 64 elements 3.208), 16 within
    1% of SHARPy's 3.326 m and 32 further below it than 16."""
    tips = {}
    for elements in (8, 32):
        case = load_case(hale.case(alpha=2.0, elements=elements))
        tips[elements] = float(solve(equilibrium_problem(case, build_model(case))).state.x[-1, 2])
    tips[16] = float(solve(untrimmed).state.x[-1, 2])
    z_ref = hale.SHARPY_TIP[2.0][1]
    step_coarse, step_fine = tips[8] - tips[16], tips[16] - tips[32]
    assert step_coarse > step_fine > 0, tips
    assert 1.2 < step_coarse / step_fine < 2.5, tips  # slower than second order (ratio 4)
    assert abs(tips[16] - z_ref) <= 0.01 * z_ref
    assert z_ref - tips[32] > abs(z_ref - tips[16])


def linear_solution(problem, lam):
    """One exact Newton step from the undeformed state: the linear aeroelastic response at load level lam."""
    topology, config, params = problem
    x0 = undeformed_state(params.beam)
    state = x0._replace(alpha=params.flight.alpha)
    r, J, _ = jax.jit(partial(equilibrium.residual, topology, config))(state, params, lam)
    return update_state(state, expand(topology, jnp.linalg.solve(J, -r)))


def tip_twist(state):
    return float(-state.R[-1][2, 0])  # nose-up pitch of the tip chord (small angles)


def test_small_load_matches_linear_and_large_load_stiffens(untrimmed):
    """At 1/100 of the dynamic pressure the nonlinear solution equals the linear one: tip deflection ratio
    within 1e-4 (measured 5e-6), tip twist ratio within 1e-3 (measured 3.5e-4), both below the effect of
    the aerodynamic stiffness (0.4%), the deflection's also below that of the induced-drag load on the
    linear solution (1.2e-4); at the full load the geometrically nonlinear wing deflects less than the linear one."""
    topology, config, params = untrimmed
    small = (topology, config, params._replace(flight=params.flight._replace(density=params.flight.density / 100)))
    nonlinear, linear = solve(small).state, linear_solution(small, 1.0)
    assert float(nonlinear.x[-1, 2] / linear.x[-1, 2]) == pytest.approx(1.0, abs=1e-4)
    assert tip_twist(nonlinear) / tip_twist(linear) == pytest.approx(1.0, abs=1e-3)
    full, full_linear = solve(untrimmed).state, linear_solution(untrimmed, 1.0)
    ratio_small = float(nonlinear.x[-1, 2] / linear.x[-1, 2])
    ratio_full = float(full.x[-1, 2] / full_linear.x[-1, 2])
    assert ratio_full < ratio_small - 0.05  # stiffening with load


def test_jacobian_is_exact_and_newton_quadratic(trimmed):
    """The Jacobian of the trimmed residual at the equilibrium equals central finite differences per block,
    each column against its own largest entry in the block: force/moment rows x translation/rotation/alpha
    columns to 1e-7 (measured 9e-10); the aerodynamic part alone (J minus J at zero density, against the
    same difference of finite differences) to 1e-5 (measured 4e-7); the trim row against its own block's
    largest entry, 1e-7 (measured 2e-9). EA = 1e9 puts 1e3 into 1e-6 of the largest entry (the
    former check), more than whole aerodynamic blocks.

    Measured by perturbing the code, largest error (full / aerodynamic part; the former check's error):
    aerodynamic stiffness dropped 1.0e-4 / 1.0 (3e-8: it passed); alpha column dropped 1.0 (8e-8);
    de_l term of d lift / d alpha dropped 2e-4 (7e-10); d lift / d q 1% off 1e-2 (2e-9); the induced-drag
    stiffness dropped (``_loads_with_stiffness``) 1.7e-2 / 5.9e-2 (1.4e-9): each now fails.
    From a perturbed equilibrium, Newton's residuals fall quadratically."""
    topology, config, params = trimmed
    sol = solve(trimmed)
    residual = jax.jit(partial(equilibrium.residual, topology, config))
    n_free = topology.free_dofs.size

    def perturbed(state, dz):
        s = update_state(state, expand(topology, dz[:n_free]))
        return s._replace(alpha=state.alpha + dz[n_free])

    def jacobians(p, h=1e-6):
        fd = jnp.stack([(residual(perturbed(sol.state, h * e), p, 1.0)[0] -
                         residual(perturbed(sol.state, -h * e), p, 1.0)[0]) / (2 * h) for e in jnp.eye(n_free + 1)], 1)
        return residual(sol.state, p, 1.0)[1], fd

    J, fd = jacobians(params)
    J0, fd0 = jacobians(params._replace(flight=params.flight._replace(density=0.0 * params.flight.density)))
    cols = dof_sets(topology.free_dofs, {"alpha": [0]})
    rows = {"translation": cols["translation"], "rotation": cols["rotation"]}
    trim = {"trim": cols["alpha"]}
    full, aero = block_errors(J, fd, rows, cols), block_errors(J - J0, fd - fd0, rows, cols)
    assert max(full.values()) <= 1e-7, full
    assert max(aero.values()) <= 1e-5, aero
    trim_errors = block_errors(J, fd, trim, cols, floor=1.0)
    assert max(trim_errors.values()) <= 1e-7, trim_errors

    # Newton at the full load from the equilibrium at 97% of it: the residual history
    state = equilibrium.solve(topology, config, params._replace(target_lift=0.97 * params.target_lift,
                              flight=params.flight._replace(density=0.97 * params.flight.density)),
                              solver.Options(steps=1)).state
    steps = []
    for _ in range(7):
        r, J, _ = residual(state, params, 1.0)
        dz = jnp.linalg.solve(J, -r)
        steps.append(float(jnp.max(jnp.abs(dz))))
        state = perturbed(state, dz)
    d = np.array(steps)
    print("Newton increments", d)  # measured: 0.11, 4.6e-4, 9.2e-5, 4.6e-9, 9e-13, 2e-15 (round-off)
    close = [k for k in range(len(d) - 1) if 1e-8 < d[k] < 1e-4]
    assert close, d
    for k in close:
        assert d[k + 1] <= 10 * d[k] ** 2 + 1e-12, d
    assert d[-1] < 1e-12


def test_trim_meets_the_weight_and_alpha_follows_weight(trimmed):
    """Trimmed lift = load_factor * weight to 1e-8; d alpha / d weight from the converged Jacobian (implicit
    function theorem) equals a central finite difference of two trimmed solves."""
    topology, config, params = trimmed
    sol = solve(trimmed)
    assert abs(float(sol.aero.lift) - 250.0) <= 1e-8 * 250.0
    r, J, _ = jax.jit(partial(equilibrium.residual, topology, config))(sol.state, params, 1.0)
    rhs = jnp.zeros(J.shape[0]).at[-1].set(1.0)  # d r / d target_lift = -e_last
    dalpha_dw = float(jnp.linalg.solve(J, rhs)[-1])
    dw = 5.0
    a_plus = solve((topology, config, params._replace(target_lift=jnp.asarray(250.0 + dw)))).state.alpha
    a_minus = solve((topology, config, params._replace(target_lift=jnp.asarray(250.0 - dw)))).state.alpha
    assert float(a_plus - a_minus) / (2 * dw) == pytest.approx(dalpha_dw, rel=1e-3)
    assert dalpha_dw > 0


def test_divergence_speed(untrimmed):
    """Within 10% of Patil-Hodges-Cesnik's 37.29 m/s, above it (3-D tip relief: measured 40.08 m/s); the same
    code with 2-D strip theory gives the strip closed form 37.15 m/s within 0.2% (measured 37.18)."""
    topology, config, params = untrimmed
    v = float(divergence_speed(topology, config, params))
    assert abs(v - hale.DIVERGENCE_SPEED) <= 0.10 * hale.DIVERGENCE_SPEED
    assert v > hale.DIVERGENCE_SPEED
    v_strip = float(divergence_speed(topology, replace(config, strip=True), params))
    assert hale.strip_divergence_speed() == pytest.approx(37.15, abs=0.01)
    assert v_strip == pytest.approx(hale.strip_divergence_speed(), rel=2e-3)


def test_continuation_into_divergence_fails_clearly(untrimmed, tmp_path, capsys):
    """At 60 m/s and zero incidence the continuation in dynamic pressure meets the divergence singularity:
    the solve stops at (V_D / V)^2 with 'singular', exit code 1, converged = false, no NaN in the result."""
    topology, config, params = untrimmed
    fast = params._replace(flight=params.flight._replace(speed=jnp.asarray(60.0), alpha=jnp.asarray(0.0)))
    sol = equilibrium.solve(topology, config, fast, solver.Options(steps=10))
    assert not bool(sol.status.converged) and bool(sol.status.singular)
    v_d = float(divergence_speed(topology, config, fast))
    assert float(sol.status.load_level) <= (v_d / 60.0) ** 2 <= float(sol.status.load_level) + 0.01

    case = tmp_path / "diverging.toml"
    case.write_text(to_toml(hale.case(alpha=0.0, speed=60.0, steps=10)))
    out = tmp_path / "result.json"
    assert main(["solve", str(case), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "singular" in err and "load level" in err
    text = out.read_text()
    assert "NaN" not in text and json.loads(text)["converged"] is False


def test_trim_beyond_what_the_wing_can_lift_fails_clearly(trimmed):
    topology, config, params = trimmed
    heavy = params._replace(target_lift=jnp.asarray(20000.0))
    sol = equilibrium.solve(topology, config, heavy, solver.Options(steps=1))
    assert not bool(sol.status.converged)
    assert abs(float(sol.state.alpha)) <= float(params.max_alpha)
    with pytest.raises(solver.ConvergenceError, match="max_alpha"):
        solve_case(hale.case(alpha=2.0, weight=20000.0))


def test_case_path_with_altitude_and_result_keys():
    """ISA at 20 km gives the HALE density; the result has the contract's keys."""
    r = solve_case(hale.case(alpha=2.0) | {"flight": {"speed": 25.0, "altitude": 20000.0, "alpha": 2.0, "mach": 0.0}})
    for key in ("CL", "CDi", "CDv", "CD", "lift", "drag", "induced_drag", "area"):
        assert math.isfinite(r["aero"][key])
    for key in ("gamma", "cl", "lift", "center"):
        assert len(r["aero"]["panels"][key]) == 16
    assert r["aero"]["area"] == pytest.approx(32.0)
    assert r["root"]["bending_moment"] > 0 and r["alpha"] == pytest.approx(2.0)
    ref = solve_case(hale.case(alpha=2.0))
    assert r["tip"]["position"][2] == pytest.approx(ref["tip"]["position"][2], rel=2e-2)  # 0.0880 vs 0.0889


def test_rigid_wing_path_through_the_cli(tmp_path):
    """`rigid = true` gives the rigid-wing coefficients (= the lattice on the undeformed geometry); an
    almost infinitely stiff structure gives the same within 1e-5; the trimmed rigid wing meets its weight."""
    from morphjax import aero

    case = hale.case(alpha=3.0) | {"rigid": True}
    path = tmp_path / "rigid.toml"
    path.write_text(to_toml(case))
    out = tmp_path / "rigid.json"
    assert main(["solve", str(path), "-o", str(out)]) == 0
    result = json.loads(out.read_text())
    model = build_model(load_case(case))
    _, _, params = equilibrium_problem(load_case(case), model)
    x0 = undeformed_state(model.beam)
    direct = aero.solve_aero(x0.x, x0.R, params.surface, params.flight, symmetric=True)
    assert result["aero"]["CL"] == pytest.approx(float(direct.CL), rel=1e-12)
    assert result["tip"]["displacement"] == [0.0, 0.0, 0.0]

    stiff = hale.case(alpha=3.0)
    for key in ("GJ", "EI_flap", "EI_edge"):
        stiff["segment"][0][key] *= 1e6
    assert solve_case(stiff)["aero"]["CL"] == pytest.approx(float(direct.CL), rel=1e-5)

    trimmed = solve_case(case | {"flight": case["flight"] | {"weight": 150.0}})
    assert trimmed["aero"]["lift"] == pytest.approx(150.0, rel=1e-10)


def test_induced_drag_load_switch_reaches_the_config():
    """`[aero] induced_drag_load` (default true, paper section 5) sets the static Config field; a wrong
    type is refused naming the key. (Off, the HALE numbers are those before the induced drag loaded the
    structure: test_E1_hale_tip_against_sharpy.)"""
    from morphjax.problem import problem_config
    from morphjax.case import CaseError

    assert problem_config(load_case(hale.case(alpha=2.0))).induced_drag_load is True
    off = hale.case(alpha=2.0) | {"aero": {"symmetric": True, "induced_drag_load": False}}
    assert problem_config(load_case(off)).induced_drag_load is False
    with pytest.raises(CaseError, match="induced_drag_load"):
        load_case(off | {"aero": {"induced_drag_load": [1.0]}})
