"""Morphing mechanisms (paper section 7): fold hinge constraints, actuation moments.

Shear (eqs. 26-27) and twist (eqs. 30-31): the moment the actuator applies is the derivative of the strain
energy with respect to the mechanism angle at the equilibrium (nodal dofs held fixed; by the envelope theorem
the applied loads do no work on that derivative), plus a linear restraint of the skin (shear) or of warping
(twist): M = dU/dpsi + k psi. Positive in the sense of a positive angle: the actuator does work M d(angle).
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.rotations import exp_so3, inverse_left_jacobian, inverse_left_jacobian_coefficients, log_so3, skew
from morphjax.structure.assembly import total_strain_energy

__all__ = [
    "MechanismAngles", "actuation_moments", "beam_with", "energy_gradient", "fold_moments", "gauss_levels",
    "hinge_system", "path_integrals",
]


@partial(jax.jit, static_argnames="topology")
def energy_gradient(topology, beam, state):
    """dU/d(element shear angle), dU/d(element twist angle): (n_el,), (n_el,) in J / rad."""
    def energy(shear, twist):
        return total_strain_energy(topology, beam._replace(shear=shear, twist=twist), state)

    return jax.grad(energy, argnums=(0, 1))(beam.shear, beam.twist)


class MechanismAngles(NamedTuple):
    """Angles (rad) of the fold (n_fold,), shear (n_shear,) and twist (n_twist,) mechanisms."""

    fold: np.ndarray
    shear: np.ndarray
    twist: np.ndarray


def beam_with(beam, mechanisms, angles):
    """The beam with the mechanisms at `angles` (element angles from the shear and twist maps)."""
    return beam._replace(fold=jnp.asarray(angles.fold, dtype=float),
                         shear=jnp.asarray(mechanisms.shear_map.T @ angles.shear),
                         twist=jnp.asarray(mechanisms.twist_map.T @ angles.twist))


def actuation_moments(topology, beam, state, mechanisms, angles):
    """Shear and twist actuation moments (N m) of each mechanism at an equilibrium state of the beam with
    its mechanisms at `angles` (`MechanismAngles`; the restraints act on those angles)."""
    g_shear, g_twist = energy_gradient(topology, beam, state)
    m = mechanisms
    shear = m.shear_map @ g_shear + m.skin_stiffness * angles.shear
    twist = m.twist_map @ g_twist + m.warping_stiffness * angles.twist
    return shear, twist


def path_integrals(levels_weights, moments, change):
    """Actuation work and energy along a path on which every angle changes linearly by `change` (n_mech,)
    rad (paper eqs. 22, 28, 32): work = int_0^1 M(l) change dl, energy = int_0^1 max(M(l) change, 0) dl (the
    actuator is not regenerative: it spends energy where it delivers work and recovers none where the loads
    drive it). moments: (n_points, n_mech) at the quadrature levels. Traceable."""
    _, w = levels_weights
    power = jnp.asarray(moments).reshape(len(w), -1) * jnp.asarray(change)[None]
    return w @ power, w @ jnp.maximum(power, 0.0)


def gauss_levels(points):
    """Gauss-Legendre levels and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(points)
    return 0.5 * (x + 1.0), 0.5 * w


# --- fold hinges (paper section 7.1) ---------------------------------------------------------------


def _hinge_terms(xm, xs, Rm, Rs, Rf, mu):
    """Hinge constraint c (6,), its Jacobian G (6, 12) and the constraint stiffness H = d(G^T mu)/dq (12, 12)
    in the increments dq = (du_m, dtheta_m, du_s, dtheta_s) (rotations as left increments R <- exp(dtheta) R).
    The collocated nodes share their position, and the slave's rotation relative to the master is the fold
    (eqs. 20-21): c = [x_s - x_m, phi], phi = log(A R_s), A = Rf^T R_m^T, Rf the fold rotation about the
    undeformed chord. A left increment turns A R_s into exp(A (dtheta_s - dtheta_m)) A R_s, so
    dphi = B (dtheta_s - dtheta_m) with B = J_l^-1(phi) A (`inverse_left_jacobian`:
    I - [phi]/2 + c [phi]^2). G^T mu puts
    -v, +v on the master's and the slave's rotations, v = A^T w, w = J_l^-T(phi) mu_r; H is the derivative of
    v with the increments: through A^T (dv = -[v] dtheta_m) and through phi (dv = A^T (dw/dphi) dphi)."""
    A = Rf.T @ Rm.T
    phi = log_so3(A @ Rs)
    B = inverse_left_jacobian(phi) @ A
    c, dc = inverse_left_jacobian_coefficients(phi @ phi)
    eye, zero = jnp.eye(3), jnp.zeros((3, 3))
    G = jnp.block([[-eye, zero, eye, zero], [zero, -B, zero, B]])
    m = mu[3:]
    pp = jnp.cross(phi, jnp.cross(phi, m))  # [phi]^2 m
    w = m + 0.5 * jnp.cross(phi, m) + c * pp  # J_l^-T m
    dw = (-0.5 * skew(m) + c * ((phi @ m) * eye + jnp.outer(phi, m) - 2.0 * jnp.outer(m, phi))
          + 2.0 * dc * jnp.outer(pp, phi))
    v = A.T @ w
    C = A.T @ dw @ B  # dv / dtheta_s
    dv_m, dv_s = -skew(v) - C, C
    H = jnp.zeros((12, 12)).at[3:6, 3:6].set(-dv_m).at[3:6, 9:12].set(-dv_s).at[9:12, 3:6].set(dv_m)
    return jnp.concatenate([xs - xm, phi]), G, H.at[9:12, 9:12].set(dv_s)


def hinge_system(topology, beam, state):
    """Fold constraints in global dofs: (G^T mu (6 n,), H (6 n, 6 n), G (6 n_fold, 6 n), c (6 n_fold,)).

    The equilibrium gains G^T mu (the multipliers are the hinge force and moment) and the constraints c = 0
    (Lagrange multipliers in the Newton system)."""
    n = 6 * topology.n_nodes
    h = np.asarray(topology.hinges, dtype=np.int32).reshape(-1, 2)
    dofs = (6 * h[:, :, None] + np.arange(6)).reshape(-1, 12)
    c, G, H = jax.vmap(_hinge_terms)(state.x[h[:, 0]], state.x[h[:, 1]], state.R[h[:, 0]], state.R[h[:, 1]],
                                     exp_so3(beam.fold[:, None] * beam.fold_axis), state.mu)
    force = jnp.zeros(n).at[dofs].add(jnp.einsum("kij,ki->kj", G, state.mu))
    stiffness = jnp.zeros((n, n)).at[dofs[:, :, None], dofs[:, None, :]].add(H)
    rows = jnp.arange(6 * h.shape[0]).reshape(-1, 6)
    jacobian = jnp.zeros((6 * h.shape[0], n)).at[rows[:, :, None], dofs[:, None, :]].add(G)
    return force, stiffness, jacobian, c.reshape(-1)


@partial(jax.jit, static_argnames="topology")
def fold_moments(topology, beam, state):
    """Fold actuation moments (n_fold,) N m: the moment the hinge applies to the slave (outboard) node,
    -(G^T mu) on its rotation dofs, about the hinge axis carried by the master, R_m c0; positive in the sense
    of a positive fold (outboard part up). Also the full hinge reaction (n_fold, 6) on the outboard part."""
    force, _, _, _ = hinge_system(topology, beam, state)
    h = np.asarray(topology.hinges, dtype=np.int32).reshape(-1, 2)
    on_slave = -force.reshape(-1, 6)[h[:, 1]]
    axis = jnp.einsum("kij,kj->ki", state.R[h[:, 0]], beam.fold_axis)
    return jnp.sum(on_slave[:, 3:] * axis, axis=-1), on_slave
