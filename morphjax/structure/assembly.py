"""Assembly of the corotational elements and nodal loads into global vectors and matrices.

Global dofs: 6 per node, (du, dtheta) with dtheta a spatial rotation increment, R <- exp(dtheta) R.
"""

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.rotations import exp_so3, skew
from morphjax.structure.element import force_and_tangent, local_deformation, local_stiffness, strain_energy

__all__ = [
    "element_frames", "element_stiffness", "external_forces", "internal_forces", "section_loads", "total_strain_energy",
    "update_state",
]


def element_stiffness(beam):
    """Local stiffness (n_el, 6, 6) of every element (flexibility method)."""
    return jax.vmap(local_stiffness)(beam.C, beam.l0)


def element_frames(beam):
    """Stress-free frames (n_el, 2, 3, 3) of the element ends, with shear and twist morphing (paper 7.2-7.3).

    Shear psi turns the element's stress-free axis about the section normal e3 while the nodal triads (the
    ribs) stay parallel to the flow (eq. 25: T0 -> T0 Rz(psi) at both ends), so shearing alone strains
    nothing. Twist phi is a stress-free relative rotation of end 2 about the element axis (eq. 29:
    T0 Rz(psi) Rx(-phi) at end 2), so end 2 turns by phi without strain. Rotations in the local frame."""
    e1, e3 = jnp.eye(3)[0], jnp.eye(3)[2]
    sheared = beam.T0 @ exp_so3(beam.shear[:, None] * e3)
    twisted = sheared @ exp_so3(-beam.twist[:, None] * e1)
    return jnp.stack([sheared, twisted], axis=1)


def _element_arrays(topology, beam, stiffness, state):
    e = topology.element_nodes
    return (state.x[e[:, 0]], state.x[e[:, 1]], state.R[e[:, 0]], state.R[e[:, 1]], element_frames(beam),
            beam.l0, stiffness)


def internal_forces(topology, beam, stiffness, state):
    """Global internal force vector (6 n_nodes,) and its tangent (6 n_nodes, 6 n_nodes).

    stiffness: (n_el, 6, 6) from `element_stiffness(beam)` (it does not change with the state)."""
    f_e, k_e = jax.vmap(force_and_tangent)(*_element_arrays(topology, beam, stiffness, state))
    dofs = topology.element_dofs
    n = 6 * topology.n_nodes
    f = jnp.zeros(n, f_e.dtype).at[dofs].add(f_e)
    k = jnp.zeros((n, n), k_e.dtype).at[dofs[:, :, None], dofs[:, None, :]].add(k_e)
    return f, k


def section_loads(topology, beam, state):
    """Internal loads (n_el, 2 ends, 6) at both end sections of every element, in its corotated frame:
    axial force (tension positive), shear along the chord and the normal (N), torque, flap and edge bending
    moments (N m), the order of the section stiffness C. End 2 carries m = K d (`element.local_stiffness`,
    d the local deformation), end 1 the same load moved back by l0 (E(0) m)."""
    x1, x2, R1, R2, T0, l0, K = _element_arrays(topology, beam, element_stiffness(beam), state)

    def one(x1, x2, R1, R2, T0, l0, K):
        m = K @ local_deformation(x1, x2, R1 @ T0[0], R2 @ T0[1], l0)
        arm = l0 * skew(jnp.array([1.0, 0.0, 0.0]))
        E1 = jnp.block([[jnp.eye(3), jnp.zeros((3, 3))], [arm, jnp.eye(3)]])
        return jnp.stack([E1 @ m, m])

    return jax.vmap(one)(x1, x2, R1, R2, T0, l0, K)


def total_strain_energy(topology, beam, state):
    """Sum of the element strain energies (J)."""
    return jnp.sum(jax.vmap(strain_energy)(*_element_arrays(topology, beam, element_stiffness(beam), state)))


def external_forces(loads, state):
    """Global nodal load vector (6 n_nodes,) and its load stiffness d(load)/d(dofs) (6 n_nodes, 6 n_nodes).

    Dead loads are constant; follower loads R @ value turn with the node: d(R v)/d(dtheta) = -[R v]x for the
    spatial rotation increment R -> exp(dtheta) R, so each node has the block [[0, -[R F]x], [0, -[R M]x]].
    """
    fF = jnp.einsum("nij,nj->ni", state.R, loads.follower_force)
    fM = jnp.einsum("nij,nj->ni", state.R, loads.follower_moment)
    f = jnp.concatenate([loads.force + fF, loads.moment + fM], axis=-1).reshape(-1)
    zero = jnp.zeros(fF.shape + (3,), f.dtype)
    blocks = jnp.concatenate([jnp.concatenate([zero, -skew(fF)], -1), jnp.concatenate([zero, -skew(fM)], -1)], -2)
    return f, _block_diagonal(blocks)


def _block_diagonal(blocks):
    """(n, 6, 6) blocks -> (6n, 6n) block-diagonal matrix."""
    n = blocks.shape[0]
    i = np.arange(n)
    return jnp.zeros((n, 6, n, 6), blocks.dtype).at[i, :, i, :].set(blocks).reshape(6 * n, 6 * n)


def update_state(state, dq):
    """Apply nodal increments dq (n_nodes, 6): x += du, R <- exp(dtheta) R."""
    return state._replace(x=state.x + dq[:, :3], R=exp_so3(dq[:, 3:]) @ state.R)
