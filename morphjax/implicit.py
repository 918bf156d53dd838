"""Implicit differentiation of converged equilibria (the implicit function theorem).

At a root r(z*, p) = 0 the state moves with the inputs p as J dz = -(dr/dp) dp, with J = dr/dz the Jacobian
at the root with respect to the increment dz of the unknowns (the Newton Jacobian of paper eq. 19); the
state's tangent follows from dz by the linearised update (for the rotations dR = [dtheta]x R). `root`
returns a converged state unchanged with that rule attached (`jax.custom_jvp`): forward mode pushes the input
tangents through one solve with J, reverse mode is its transpose (one solve with J^T). The solver's inputs
are `stop_gradient`ed, so nothing is ever differentiated through the Newton or continuation iterations.

J is neither evaluated nor factored again: the rule solves with the factors of the last J the Newton loop
evaluated (`solver.solve(..., factors=True)`; the transpose solve uses the same factors, transposed). That J
is the one at the returned state z when the last iteration's residual or increment was within tolerance,
else (convergence predicted, `solver._iteration`) the one at the iterate z_k before the last increment
dz_k = z - z_k, |dz_k|_inf <= tol max(L, 1) (tol the solver tolerance, L the structure's length). The first
solve's relative error is then eps = ||J(z_k)^-1 (J(z) - J(z_k))||, which is not of the order of tol: the
geometric stiffness follows the axial force, EA times the strain, so a 1e-9 m increment of a beam with
EA = 1e9 N changes it by newtons (measured on the 20-element HALE wing: eps up to 4e-5). One step of iterative
refinement with the exact J(z) applied as a product, dz += J(z_k)^-1 (-dr - J(z) dz) (J(z) dz: the jvp of r
along the state tangent of dz, no assembly), leaves eps^2 (the trimmed HALE wing's gradients: within 3e-9 of
those with J(z) assembled), and changes nothing where J(z_k) = J(z). Where the solve ended with chord
increments (`solver.Status.chord`: a warm start's factors are of an earlier iterate, eps of order one) the
rule factors J(z) itself (`jacobian`), only when the state is differentiated.
"""

from functools import partial

import jax
import jax.numpy as jnp

from morphjax import linear

__all__ = ["root"]


def root(residual, tangent, state, params, factors, jacobian=None, stale=False):
    """The converged `state` of residual(state, params) = 0, differentiable in `params` (any pytree).

    residual(state, params) -> r (n,); tangent(state, dz) -> the state's tangent (a pytree like `state`) for
    an increment dz (n,); factors: `linear.Factors` of J = dr/dz at the state (see the module docstring);
    jacobian: (state, params) -> those factors evaluated, used instead where `stale` (a bool, possibly traced:
    `solver.Status.chord`). The functions must not capture traced arrays. The derivative is that of the root
    only if `state` is one (check the solver status)."""
    state, factors, stale = jax.lax.stop_gradient((state, factors, jnp.asarray(stale)))
    return _root(residual, tangent, jacobian, state, params, factors, stale)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _root(residual, tangent, jacobian, state, params, factors, stale):
    return state


@_root.defjvp
def _root_jvp(residual, tangent, jacobian, primals, tangents):
    state, params, factors, stale = primals
    if jacobian is not None:
        factors = jax.lax.cond(stale, lambda: jacobian(state, params), lambda: factors)
    _, dr = jax.jvp(lambda p: residual(state, p), (params,), (tangents[1],))
    dz = linear.solve(factors, -dr)
    _, jdz = jax.jvp(lambda s: residual(s, params), (state,), (tangent(state, dz),))  # J(z) dz
    dz = dz - linear.solve(factors, dr + jdz)
    return state, tangent(state, dz)
