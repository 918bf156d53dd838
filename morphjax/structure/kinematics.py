"""Kinematics of the beam mesh: its spanning tree, the Newton update that keeps the stiff strains of the
linear increment, the extrapolation of states along a path of equilibria, and the stress-free shape of a
morphed beam (closed form)."""

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.model import State, undeformed_state
from morphjax.rotations import exp_so3, log_so3, skew
from morphjax.structure.assembly import element_frames
from morphjax.structure.element import local_deformation

__all__ = ["LOCAL_ITERATIONS", "extrapolate", "spanning_tree", "stress_free_state", "update"]

LOCAL_ITERATIONS = 3  # Newton iterations of the element chords in `update` (quadratic from a 2nd-order guess)


@lru_cache(maxsize=None)
def spanning_tree(topology):
    """The mesh as a static forest grown from the clamped nodes over the elements and the fold hinges.

    Returns (growth, paths): growth (k, 4), rows (node, parent, edge, sign) in growth order, edge an element
    index (or n_el + h for hinge h) joining node to its parent, sign +1 when the edge runs parent -> node;
    paths (n_nodes, n_el): +-1 for every element on the path from a clamp to the node (its sign along the
    path). Nodes that no clamp reaches are roots of their own."""
    n_el = topology.n_elements
    edges = list(topology.elements) + list(topology.hinges)
    links = [[] for _ in range(topology.n_nodes)]
    for e, (a, b) in enumerate(edges):
        links[a].append((b, e, 1))
        links[b].append((a, e, -1))
    seen, queue, growth = set(topology.clamped), list(topology.clamped), []
    paths = np.zeros((topology.n_nodes, n_el))
    while queue:
        parent = queue.pop(0)
        for node, e, sign in links[parent]:
            if node not in seen:
                seen.add(node)
                queue.append(node)
                growth.append((node, parent, e, sign))
                paths[node] = paths[parent]
                if e < n_el:
                    paths[node, e] += sign
    return np.asarray(growth, dtype=np.int32).reshape(-1, 4), paths


def _spin(v):
    k = skew(v)
    return jnp.eye(3) + k + 0.5 * k @ k


def _stiff_strains(c, T1, T2, l0):
    """The axial and shear part (3,) of an element's deformation (`local_deformation`: l - l0 and
    l0 e1 x theta_1) for the chord c = x2 - x1 (m) and the end triads T1, T2."""
    return local_deformation(jnp.zeros(3), c, T1, T2, l0)[:3]


def _chord(c, dc, T1, T2, w1, w2, T1_new, T2_new, l0):
    """The chord (3,) after the increment (dc, w1, w2) that gives the element the stiff strains of the linear
    increment with the end triads T1_new, T2_new: s(c', T1_new, T2_new) = s(c, T1, T2) + ds (s =
    `_stiff_strains`, ds its linearisation along the increment), by Newton on the 3 x 3 system from
    c' = exp(w) c + (dc . c) c / |c|^2, the chord turned by the rotation w = c x dc / |c|^2 that carries the
    part of dc normal to c."""
    s0, ds = jax.jvp(lambda t: _stiff_strains(c + t * dc, _spin(t * w1) @ T1, _spin(t * w2) @ T2, l0), (0.0,), (1.0,))
    w = jnp.cross(c, dc) / (c @ c)
    chord = exp_so3(w) @ c + (dc @ c) / (c @ c) * c

    def newton(chord, _):
        s, J = _stiff_strains(chord, T1_new, T2_new, l0), jax.jacfwd(_stiff_strains)(chord, T1_new, T2_new, l0)
        return chord - jnp.linalg.solve(J, s - s0 - ds), None

    return jax.lax.scan(newton, chord, None, LOCAL_ITERATIONS)[0]


def update(topology, beam, state, dq):
    """Apply nodal increments dq (n_nodes, 6) [du m, dtheta rad] to (x, R) so that the elements deform as
    the linear increment says, with the second-order terms that the plain update x + du, R <- exp(dtheta) R
    adds taken out where they load stiff modes.

    Rotations: along the `spanning_tree`, R_b <- S_b R_b with S_b = S_a exp(dtheta_b - dtheta_a) for the
    edge a -> b (S = I at a clamp): the relative rotation of the edge's ends changes by the linear increment
    itself (exp(R_a^T (dtheta_b - dtheta_a)) in a's frame), where exp(dtheta_b) exp(-dtheta_a) would add
    dtheta_b x dtheta_a / 2, a curvature as large as the step's rotations times its change of curvature
    (edgewise, against EI_edge >> EI_flap). Translations: every element chord is set (`_chord`) so that its
    axial and shear strains are those of the linear increment, the positions summed from the clamps along
    the tree (a fold slave follows its master); x + du stretches an element it turns by |c| (sec w - 1).
    With the stiff axial, shear and edgewise modes of a slender wing those strains are large forces and
    Newton's next iterations go back and forth undoing them. The update differs from the plain one at second
    order in dq, so Newton stays quadratic (`equilibrium.state_tangent` is its linearisation) with the
    stress-free frames of any morphing level of the beam (those of the residual's level keep its strains)."""
    growth, paths = spanning_tree(topology)
    S = exp_so3(dq[:, 3:])
    if growth.shape[0]:
        node, parent = jnp.asarray(growth[:, 0]), jnp.asarray(growth[:, 1])
        relative = exp_so3(dq[node, 3:] - dq[parent, 3:])
        S = jax.lax.scan(lambda S, k: (S.at[node[k]].set(S[parent[k]] @ relative[k]), None), S,
                         jnp.arange(growth.shape[0]))[0]
    R = S @ state.R
    x = state.x + dq[:, :3]
    e = topology.element_nodes
    if e.shape[0]:
        frames = element_frames(beam)
        c, dc = state.x[e[:, 1]] - state.x[e[:, 0]], dq[e[:, 1], :3] - dq[e[:, 0], :3]
        T1, T2 = state.R[e[:, 0]] @ frames[:, 0], state.R[e[:, 1]] @ frames[:, 1]
        chord = jax.vmap(_chord)(c, dc, T1, T2, dq[e[:, 0], 3:], dq[e[:, 1], 3:], R[e[:, 0]] @ frames[:, 0],
                                 R[e[:, 1]] @ frames[:, 1], beam.l0)
        x = x + jnp.asarray(paths) @ (chord - c - dc)
    return state._replace(x=x, R=R)


def extrapolate(topology, states, weights):
    """The states sum_j w_j s_j of states s_j (a `State` whose leaves have the k states on their leading axis,
    the last the reference) with weights w (..., k), each row summing to 1 (Lagrange extrapolation along a
    path of equilibria; leading axes of w lead the result's leaves), formed so that the stiff strains follow
    the same rule as the soft ones: the rotations in the tangent space at the reference, R = exp(sum_j w_j
    log(R_j R_ref^T)) R_ref; every element chord in the frame of its first node, c = R_a sum_j w_j R_a,j^T
    (x_b,j - x_a,j), the positions summed from the clamps along the `spanning_tree` (a fold slave follows its
    master); multipliers and alpha as they are. Extrapolating the positions themselves would stretch every
    element that turns, by about its length times the square of the rotation change: large axial forces in a
    stiff beam."""
    ref = jax.tree_util.tree_map(lambda a: a[-1], states)
    w = jnp.asarray(weights)
    turn = log_so3(states.R @ jnp.swapaxes(ref.R, -1, -2)[None])  # (k, n_nodes, 3)
    R = exp_so3(jnp.einsum("...j,jni->...ni", w, turn)) @ ref.R
    lead = w.shape[:-1]
    x = jnp.broadcast_to(ref.x, lead + ref.x.shape)
    e = topology.element_nodes
    if e.shape[0]:
        local = jnp.einsum("jnki,jnk->jni", states.R[:, e[:, 0]], states.x[:, e[:, 1]] - states.x[:, e[:, 0]])
        chord = jnp.einsum("...nik,...nk->...ni", R[..., e[:, 0], :, :], jnp.einsum("...j,jni->...ni", w, local))
        _, paths = spanning_tree(topology)
        x = x + jnp.einsum("mn,...ni->...mi", jnp.asarray(paths), chord - (ref.x[e[:, 1]] - ref.x[e[:, 0]]))
    alpha = None if ref.alpha is None else jnp.tensordot(w, states.alpha, axes=(-1, 0))
    return State(x, R, jnp.tensordot(w, states.mu, axes=(-1, 0)), alpha)


def stress_free_state(topology, beam):
    """The unloaded equilibrium of the beam with its mechanisms at their angles, in closed form: every element
    strain-free (both end triads R_i T0_i equal to its rigid frame, the chord l0 along its first axis), every
    fold hinge closed (R_s = R_m Rf, x_s = x_m), built from the clamps out along the `spanning_tree`.

    An element a -> b gives R_b = R_a T0_a T0_b^T and x_b = x_a + l0 R_a T0_a e1 (T0 the morphed stress-free
    frames, `element_frames`); grown from b, the inverse. Forces and multipliers are zero: the exact root of
    the unloaded residual with the mechanisms at their angles."""
    growth, _ = spanning_tree(topology)
    state = undeformed_state(beam)
    if not growth.shape[0]:
        return state
    frames = element_frames(beam)
    fold = exp_so3(beam.fold[:, None] * beam.fold_axis)
    relative = jnp.concatenate([frames[:, 0] @ jnp.swapaxes(frames[:, 1], -1, -2), fold])  # R_b = R_a Q
    arm = jnp.concatenate([beam.l0[:, None] * frames[:, 0, :, 0], jnp.zeros((fold.shape[0], 3))])
    node, parent, edge, sign = (jnp.asarray(a) for a in growth.T)
    forward = sign[:, None] > 0
    Q = jnp.where(forward[:, :, None], relative[edge], jnp.swapaxes(relative[edge], -1, -2))
    # grown b -> a: x_a = x_b - l0 R_a T0_a e1 = x_b - R_b Q^T arm
    v = jnp.where(forward, arm[edge], -jnp.einsum("kji,kj->ki", relative[edge], arm[edge]))

    def grow(xR, k):
        x, R = xR
        R_p = R[parent[k]]
        return (x.at[node[k]].set(x[parent[k]] + R_p @ v[k]), R.at[node[k]].set(R_p @ Q[k])), None

    (x, R), _ = jax.lax.scan(grow, (state.x, state.R), jnp.arange(growth.shape[0]))
    return state._replace(x=x, R=R)
