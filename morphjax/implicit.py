"""Implicit differentiation of converged equilibria (the implicit function theorem).

At a root r(z*, p) = 0 the state moves with the inputs p as J dz = -(dr/dp) dp, with J = dr/dz the Jacobian
at the root with respect to the increment dz of the unknowns (the Newton Jacobian of paper eq. 19); the
state's tangent follows from dz by the linearised update (for the rotations dR = [dtheta]x R). `root`
returns a converged state unchanged with that rule attached (`jax.custom_jvp`): forward mode pushes the input
tangents through one solve with J, reverse mode is its transpose (one solve with J^T). The solver's inputs
are `stop_gradient`ed, so nothing is ever differentiated through the Newton or continuation iterations.
"""

from functools import partial

import jax
import jax.numpy as jnp


def root(residual, jacobian, tangent, state, params):
    """The converged `state` of residual(state, params) = 0, differentiable in `params` (any pytree).

    residual(state, params) -> r (n,); jacobian(state, params) -> J (n, n), dr/dz at the state;
    tangent(state, dz) -> the state's tangent (a pytree like `state`) for an increment dz (n,).
    The three functions must not capture traced arrays. The derivative is that of the root only if `state`
    is one (check the solver status)."""
    return _root(residual, jacobian, tangent, jax.lax.stop_gradient(state), params)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _root(residual, jacobian, tangent, state, params):
    return state


@_root.defjvp
def _root_jvp(residual, jacobian, tangent, primals, tangents):
    state, params = primals
    _, dr = jax.jvp(lambda p: residual(state, p), (params,), (tangents[1],))
    dz = jnp.linalg.solve(jacobian(state, params), -dr)
    return state, tangent(state, dz)
