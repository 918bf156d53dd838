"""The static equilibrium of a wing, structural or aeroelastic (aerodynamics optional), reduced to the free
dofs, and its jitted solve.

r(p) = f_int(p) - f_a(p, lam q, alpha) - lam f_ext(p) = 0 (paper eqs. 5 and 15; f_a only when the problem
has a lifting surface), optionally with the trim equation (eqs. 16-18); J = dr/dp exact. One residual
serves Newton, the tangent, the gradients and the analyses of `morphjax.analysis`.
"""

from dataclasses import dataclass, replace
from functools import partial
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp

from morphjax import aero, implicit, linear, solver
from morphjax.aero import AeroResult
from morphjax.model import Beam, Loads, State, undeformed_state
from morphjax.morphing import hinge_system
from morphjax.rotations import skew
from morphjax.structure import kinematics
from morphjax.structure.assembly import element_stiffness, external_forces, internal_forces

__all__ = [
    "Config", "MAX_ROTATION_INCREMENT", "Params", "Solution", "UNLOADED_SIGN", "characteristic_length",
    "constrained_system", "expand", "flight_at", "initial_state", "is_chain", "levels", "lift_direction",
    "limited_update", "morphed", "residual", "root_reaction", "solve", "state_tangent", "structural_params",
    "update",
]


@dataclass(frozen=True)
class Config:
    """Static settings of an equilibrium problem: whether the continuation morphs first and loads after
    (`levels`), and of the aerodynamic model (used only when the problem has a lifting surface): mirror
    image wing, finite wake (None: semi-infinite legs), whether alpha is trimmed (an unknown) or prescribed,
    2-D strip theory instead of the lattice, and whether each panel's induced drag loads the structure
    (paper section 5, `aero.solve_aero`)."""

    symmetric: bool = True
    wake_length: Optional[float] = None
    trim: bool = False
    strip: bool = False
    staged: bool = False
    induced_drag_load: bool = True

    def aero_settings(self):
        """The keywords of `aero.solve_aero` (and its stiffness) that this configuration fixes."""
        return dict(symmetric=self.symmetric, wake_length=self.wake_length, strip=self.strip,
                    induced_drag_load=self.induced_drag_load)


class Params(NamedTuple):
    """Traced numbers of an equilibrium problem: the beam, its local element stiffness (n_el, 6, 6) from
    `element_stiffness(beam)`, the applied loads and, for a static aeroelastic problem, the lifting surface
    and flight condition (alpha: prescribed, or the initial guess when trimming); target_lift:
    load_factor * weight (N, whole aircraft), the trimmed lift; max_alpha: the largest |alpha| (rad) a trim
    may reach (the attached-flow range of the model): beyond it the residual is NaN, so the Newton step
    fails and the continuation stops there. Without a surface (None) the problem is structural."""

    beam: Beam
    stiffness: jnp.ndarray
    loads: Loads
    surface: Optional[aero.Surface] = None
    flight: Optional[aero.Flight] = None
    target_lift: Optional[jnp.ndarray] = None
    max_alpha: Optional[jnp.ndarray] = None


def structural_params(beam, loads):
    """`Params` of the loaded beam without aerodynamics."""
    return Params(beam, element_stiffness(beam), loads)


def morphed(beam, lam):
    """The beam at morphing level lam: angles lam * angle (the lambda of paper eq. 21)."""
    return beam._replace(shear=lam * beam.shear, twist=lam * beam.twist, fold=lam * beam.fold)


def levels(lam, staged):
    """(morphing level, load level) at continuation parameter lam. Staged: the wing is morphed before it is
    loaded, its unloaded morphed shape given in closed form (`stress_free_state`, where the continuation
    starts), and the loads (and the dynamic pressure) grow with lam. Otherwise both grow together from the
    unmorphed wing (lam of paper eq. 21)."""
    if not staged:
        return lam, lam
    return 1.0, lam


def initial_state(topology, config, params):
    """Where the continuation starts: the unloaded morphed wing (staged), else the undeformed one; with
    aerodynamics alpha is the flight condition's (the trim's initial guess)."""
    beam = params.beam
    state = kinematics.stress_free_state(topology, beam) if config.staged else undeformed_state(beam)
    if params.surface is None:
        return state
    return state._replace(alpha=jnp.asarray(params.flight.alpha, dtype=float))


def constrained_system(topology, beam, state, r_full, J_full):
    """Reduce a global residual (6 n,) and Jacobian to the free dofs and add the fold constraints with their
    Lagrange multipliers: unknowns [free dofs, mu], r = [r_free + (G^T mu)_free, c],
    J = [[J_free + H_free, G_free^T], [G_free, 0]]."""
    free = topology.free_dofs
    g_mu, h, G, c = hinge_system(topology, beam, state)
    Gf = G[:, free]
    r = jnp.concatenate([(r_full + g_mu)[free], c])
    J = jnp.block([[(J_full + h)[free][:, free], Gf.T], [Gf, jnp.zeros((c.size, c.size))]])
    return r, J


def is_chain(topology):
    """Whether the structural Jacobian is a chain (`linear.chain_factor`): nodes 0..n-1 joined in order, node 0
    the only clamp, no fold hinges."""
    return (not topology.hinges and topology.clamped == (0,)
            and topology.elements == tuple((i, i + 1) for i in range(topology.n_nodes - 1)))


def expand(topology, dz):
    """Free-dof increment (n_free,) -> nodal increments (n_nodes, 6), zero on clamped nodes."""
    return jnp.zeros(6 * topology.n_nodes, dz.dtype).at[topology.free_dofs].set(dz, unique_indices=True).reshape(-1, 6)


def state_tangent(topology, state, dz):
    """The tangent of a state (x, R, mu[, alpha]) along an increment dz = [free dofs, fold multipliers
    (, alpha)]: dx = du, dR = [dtheta]x R, dmu, dalpha (the linearised `limited_update`)."""
    n_free = topology.free_dofs.size
    dq = expand(topology, dz[:n_free])
    tangent = state._replace(x=dq[:, :3], R=skew(dq[:, 3:]) @ state.R,
                             mu=dz[n_free:n_free + state.mu.size].reshape(state.mu.shape))
    if state.alpha is not None:
        tangent = tangent._replace(alpha=dz[-1] if dz.size > n_free + state.mu.size else 0.0 * state.alpha)
    return tangent


MAX_ROTATION_INCREMENT = 2.0  # rad per Newton iteration


def limited_update(topology, beam, state, dz):
    """Newton update of [free dofs, fold multipliers] (`kinematics.update`: the element chords keep the stiff
    strains of the linear increment) with the nodal rotation increments capped at MAX_ROTATION_INCREMENT (the
    whole increment scaled down uniformly): far from equilibrium a full Newton step of a slender beam can turn
    nodes by several radians and leave the basin of convergence; near it the cap is inactive and the
    convergence stays quadratic. beam: its frames set the strains the update keeps (any morphing level:
    the update differs from x + du at second order whichever)."""
    n_free = topology.free_dofs.size
    dq = expand(topology, dz[:n_free])
    largest = jnp.max(jnp.linalg.norm(dq[:, 3:], axis=-1), initial=0.0)
    factor = jnp.minimum(1.0, MAX_ROTATION_INCREMENT / jnp.maximum(largest, 1e-300))
    state = kinematics.update(topology, beam, state, dq * factor)
    return state._replace(mu=state.mu + factor * dz[n_free:].reshape(state.mu.shape))


# sign of det J of the unloaded problem at its start (stress-free, lam = 0): K of the clamped tree is positive
# definite on the free dofs and bordered by 6 rows per fold hinge, [[K, G^T], [G, 0]], whose determinant has the
# sign (-1)^(6 n_fold) = +1; the trim row is (0, ..., 1) there (no dynamic pressure). A warm start must keep it.
UNLOADED_SIGN = 1.0


def characteristic_length(beam):
    """Size of the structure (m): the largest node distance from the root."""
    return jnp.max(jnp.linalg.norm(beam.x0 - beam.x0[0], axis=-1))


def root_reaction(x, nodal_loads):
    """Force and moment (6,) that the clamp at node 0 applies: minus the resultant of all nodal loads
    (n_nodes, 6) [force N, moment N m] about the root, by global equilibrium."""
    force = jnp.sum(nodal_loads[:, :3], axis=0)
    moment = jnp.sum(jnp.cross(x - x[0], nodal_loads[:, :3]) + nodal_loads[:, 3:], axis=0)
    return -jnp.concatenate([force, moment])


class Solution(NamedTuple):
    """A converged (or partial) equilibrium: the state, the solver status, the reaction force and moment
    (6,) that the clamp applies at the root node (body frame), and the aerodynamic result at the state
    reached (None without aerodynamics)."""

    state: State
    status: solver.Status
    reaction: jnp.ndarray
    aero: Optional[AeroResult] = None


def flight_at(config, params, state, lam):
    """The flight condition at load level lam: dynamic pressure lam * q (density scaled), alpha of the state
    when trimmed (else the prescribed one)."""
    alpha = state.alpha if config.trim else params.flight.alpha
    return params.flight._replace(alpha=alpha, density=lam * params.flight.density)


def lift_direction(alpha):
    """e_l = (-sin a, 0, cos a) (paper eq. 17) and its derivative with respect to alpha."""
    s, c = jnp.sin(alpha), jnp.cos(alpha)
    return jnp.stack([-s, 0.0 * s, c]), jnp.stack([-c, 0.0 * s, -s])


def residual(topology, config, state, params, lam, tangent=True):
    """(r, J, scale) over [free dofs, fold multipliers (, alpha when trimmed)] of
    f_int(p) - f_a(p, lam q, alpha) - lam f_ext = 0 (paper eqs. 5 and 15, f_a = 0 without a surface), and
    when trimmed the lift equation lift(p, alpha) - lam * target_lift = 0 with alpha an unknown (eqs. 16-18).

    J is exact: the structural tangent (jacfwd per element), minus the aerodynamic stiffness (assembled
    from local derivatives, `aero.solve_aero_with_stiffness`), minus the follower-load stiffness.
    scale: the force scale of the relative tolerance. tangent=False: r only (J is None), without the
    aerodynamic stiffness (the implicit gradient's dr/dp).
    """
    n = 6 * topology.n_nodes
    free = topology.free_dofs
    morph, lam = levels(lam, config.staged)
    beam = morphed(params.beam, morph)
    f_int, k_int = internal_forces(topology, beam, params.stiffness, state)
    f_ext, k_ext = external_forces(params.loads, state)
    if params.surface is None:
        r, J = constrained_system(topology, beam, state, f_int - lam * f_ext, k_int - lam * k_ext)
        scale = jnp.linalg.norm(f_int[free]) + jnp.linalg.norm(lam * f_ext[free])
        return r, J if tangent else None, scale + 1e-300
    flight = flight_at(config, params, state, lam)
    if tangent:
        res, stiff = aero.solve_aero_with_stiffness(state.x, state.R, params.surface, flight,
                                                    **config.aero_settings())
        k_a = stiff.dq.reshape(n, n)
    else:
        res, k_a = aero.solve_aero(state.x, state.R, params.surface, flight, **config.aero_settings()), 0.0
    f_a = jnp.concatenate([res.force, res.moment], -1).reshape(-1)
    r, J = constrained_system(topology, beam, state, f_int - f_a - lam * f_ext, k_int - k_a - lam * k_ext)
    scale = jnp.linalg.norm(f_int[free]) + jnp.linalg.norm(f_a[free]) + jnp.linalg.norm(lam * f_ext[free])
    if not config.trim:
        return r, J if tangent else None, scale + 1e-300
    # trim: whole-aircraft lift from the nodal forces, e_l . sum F (x2 for the mirror wing)
    k = 2.0 if config.symmetric else 1.0
    e_l, de_l = lift_direction(state.alpha)
    force_sum = jnp.sum(res.force, axis=0)
    lift = k * e_l @ force_sum
    target = lam * params.target_lift
    # without dynamic pressure (the morphing stage) the lift says nothing about alpha: hold it instead
    loaded = lam > 0.0
    trim = jnp.where(loaded, lift - target, state.alpha - params.flight.alpha)
    r = jnp.where(jnp.abs(state.alpha) <= params.max_alpha, jnp.concatenate([r, trim[None]]), jnp.nan)
    scale = scale + jnp.abs(target) + 1e-300
    if not tangent:
        return r, None, scale
    multipliers = jnp.zeros(state.mu.size)
    dlift_dq = jnp.concatenate([k * jnp.einsum("x,ixkb->kb", e_l, stiff.dq[:, :3]).reshape(-1)[free], multipliers])
    dlift_da = k * (de_l @ force_sum + e_l @ jnp.sum(stiff.dalpha[:, :3], axis=0))
    dr_da = jnp.concatenate([-stiff.dalpha.reshape(-1)[free], multipliers])
    trim_row = jnp.where(loaded, jnp.append(dlift_dq, dlift_da), jnp.zeros(dlift_dq.size + 1).at[-1].set(1.0))
    J = jnp.block([[J, dr_da[:, None]], [trim_row[None]]])
    return r, J, scale


def update(topology, config, beam, state, dz):
    """Apply a Newton increment to (x, R, mu) (`limited_update`) and to alpha if trimmed."""
    if not config.trim:
        return limited_update(topology, beam, state, dz)
    return limited_update(topology, beam, state, dz[:-1])._replace(alpha=state.alpha + dz[-1])


@partial(jax.jit, static_argnames=("topology", "config", "options"))
def solve(topology, config, params, options=solver.Options(), start=None, warm=True):
    """Static equilibrium, structural or aeroelastic (with a surface in `params`): continuation in the loads
    and the dynamic pressure from 0 to 1, or from `start` (a `State` of the same mesh, `solver.solve`) where
    `warm` (a traced bool: one program for both); a `Solution`. The state (and all that follows from it) is
    differentiable in every number of `params` by implicit differentiation (`implicit.root`), in forward and
    reverse mode and under `jax.vmap`."""
    aerodynamic = params.surface is not None
    if config.trim and not aerodynamic:
        raise ValueError("a trimmed problem needs a lifting surface (Params.surface)")
    if aerodynamic:  # the lattice couples every node: never a chain Jacobian
        options = replace(options, linear_solver="lu")
    elif options.linear_solver == "auto":  # decided from the static topology, not per iteration
        options = replace(options, linear_solver="chain" if is_chain(topology) else "lu")
    equations = partial(residual, topology, config)
    state, status, factors = solver.solve(
        equations,
        lambda s, dz, p: update(topology, config, p.beam, s, dz),
        jax.lax.stop_gradient(initial_state(topology, config, params)), jax.lax.stop_gradient(params),
        characteristic_length(params.beam), options, start, UNLOADED_SIGN, factors=True, warm=warm,
        residual_only=partial(equations, tangent=False))
    kind = solver.linear_kind(options)
    state = implicit.root(lambda s, p: equations(s, p, 1.0, tangent=False)[0], partial(state_tangent, topology),
                          state, params, factors, lambda s, p: linear.factor(equations(s, p, 1.0)[1], kind)[0],
                          status.chord)
    lam = levels(status.load_level, config.staged)[1]
    f_ext, _ = external_forces(params.loads, state)
    if not aerodynamic:
        return Solution(state, status, root_reaction(state.x, lam * f_ext.reshape(-1, 6)))
    if not config.trim:
        state = state._replace(alpha=jnp.asarray(params.flight.alpha, dtype=float))
    result = aero.solve_aero(state.x, state.R, params.surface, flight_at(config, params, state, lam),
                             **config.aero_settings())
    loads = jnp.concatenate([result.force, result.moment], -1) + lam * f_ext.reshape(-1, 6)
    return Solution(state, status, root_reaction(state.x, loads), result)
