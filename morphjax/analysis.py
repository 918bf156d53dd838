"""Analyses of an aeroelastic equilibrium problem beyond its solve: the static divergence of the undeformed
wing and the linearised response about the unloaded shape (the small-load limit of the nonlinear solve)."""

from functools import partial

import jax
import jax.numpy as jnp

from morphjax import aero, solver
from morphjax.equilibrium import residual, solve, update
from morphjax.model import undeformed_state
from morphjax.structure.assembly import internal_forces

__all__ = ["divergence_dynamic_pressure", "divergence_speed", "linear_response"]


@partial(jax.jit, static_argnames=("topology", "config"))
def divergence_dynamic_pressure(topology, config, params):
    """Static divergence: the lowest dynamic pressure q_D (Pa) at which the aeroelastic tangent at the
    undeformed state, K - q A, becomes singular (A the aerodynamic stiffness per unit dynamic pressure at
    alpha = 0): q_D = 1 / max mu over the real positive eigenvalues mu of K^-1 A. inf if there is none.
    """
    state = undeformed_state(params.beam)
    free = topology.free_dofs
    n = 6 * topology.n_nodes
    _, k = internal_forces(topology, params.beam, params.stiffness, state)
    unit = params.flight._replace(alpha=jnp.zeros(()), density=2.0 / params.flight.speed**2)
    _, stiff = aero.solve_aero_with_stiffness(state.x, state.R, params.surface, unit, **config.aero_settings())
    a = stiff.dq.reshape(n, n)[free][:, free]
    mu = jnp.linalg.eigvals(jnp.linalg.solve(k[free][:, free], a))
    real = (jnp.abs(mu.imag) <= 1e-9 * jnp.abs(mu)) & (mu.real > 0)
    return 1.0 / jnp.max(jnp.where(real, mu.real, 0.0))


def divergence_speed(topology, config, params):
    """Divergence speed (m/s) at the case's density: sqrt(2 q_D / rho)."""
    return jnp.sqrt(2.0 * divergence_dynamic_pressure(topology, config, params) / params.flight.density)


@partial(jax.jit, static_argnames=("topology", "config", "options"))
def linear_response(topology, config, params, options=solver.Options()):
    """The linearised aeroelastic response about the unloaded (morphed) shape: (unloaded state, linear
    state), the second one exact Newton step at the full load from the first. The nonlinear solution tends
    to it as the load vanishes (the small-load check of the geometric nonlinearity)."""
    unloaded = params._replace(flight=params.flight._replace(density=0.0 * params.flight.density),
                               target_lift=0.0 * params.target_lift, loads=jax.tree_util.tree_map(
                                   lambda a: 0.0 * a, params.loads))
    base = solve(topology, config, unloaded, options).state
    r, J, _ = residual(topology, config, base, params, 1.0)
    return base, update(topology, config, params.beam, base, jnp.linalg.solve(J, -r))
