"""The beam model: static mesh topology plus traced arrays, built from a chain of segments.

Topology (node count, connectivity, clamped nodes) is static and hashable, so that it can be a static argument
of `jax.jit`; every physical number lives in the `Beam` pytree of arrays, so that jit, vmap and grad work over
stiffness, geometry and loads without recompiling.
"""

from dataclasses import dataclass
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.rotations import exp_so3

__all__ = [
    "Beam", "Loads", "Mechanisms", "Mesh", "Model", "Sections", "State", "Topology", "build_model", "mesh_chain",
    "node_index", "section_frame", "topology_of", "undeformed_state",
]


@dataclass(frozen=True)
class Topology:
    """Static mesh description: `elements[e] = (node_a, node_b)`, `clamped` nodes fixed in space, fold
    `hinges[k] = (master, slave)`: two collocated nodes, the slave (outboard side) appended after the
    `n_chain` nodes of the chain, so that chain node indices are the case's."""

    n_nodes: int
    elements: tuple[tuple[int, int], ...]
    clamped: tuple[int, ...] = (0,)
    hinges: tuple[tuple[int, int], ...] = ()

    @property
    def n_chain(self):
        """Nodes of the chain, root (0) to tip (n_chain - 1), without the fold slaves."""
        return self.n_nodes - len(self.hinges)

    @property
    def tip(self):
        return self.n_chain - 1

    @property
    def n_elements(self):
        return len(self.elements)

    @property
    def element_nodes(self):
        """(n_el, 2) int array of element end nodes."""
        return np.asarray(self.elements, dtype=np.int32).reshape(-1, 2)

    @property
    def element_dofs(self):
        """(n_el, 12) global dof indices of each element: 6 per node (3 translations, 3 rotations)."""
        e = self.element_nodes
        return (6 * e[:, :, None] + np.arange(6)).reshape(-1, 12)

    @property
    def free_dofs(self):
        """Global dof indices that are not clamped."""
        fixed = {6 * n + k for n in self.clamped for k in range(6)}
        return np.array([d for d in range(6 * self.n_nodes) if d not in fixed], dtype=np.int32)


class Beam(NamedTuple):
    """Traced numbers of the structure.

    x0: (n_nodes, 3) undeformed node positions (m); T0: (n_el, 3, 3) element initial frames (columns e1 along
    the element, e2, e3 the section axes); l0: (n_el,) undeformed lengths (m); C: (n_el, 2, 6, 6) section
    stiffness at the element ends (N, N m^2); shear, twist: (n_el,) morphing angles of each element (rad):
    the element's own sweep angle (sign: positive moves its outboard end downstream) and its share of a
    segment's twist (positive nose up), see `structure.assembly.element_frames`.
    """

    x0: jnp.ndarray
    T0: jnp.ndarray
    l0: jnp.ndarray
    C: jnp.ndarray
    shear: jnp.ndarray
    twist: jnp.ndarray
    fold_axis: jnp.ndarray
    fold: jnp.ndarray


class Loads(NamedTuple):
    """Nodal loads (n_nodes, 3) each, body frame: dead force (N) and moment (N m); follower force and moment
    given in the undeformed orientation and turned with the node (R @ value)."""

    force: jnp.ndarray
    moment: jnp.ndarray
    follower_force: jnp.ndarray
    follower_moment: jnp.ndarray

    @classmethod
    def zeros(cls, n_nodes):
        z = jnp.zeros((n_nodes, 3))
        return cls(z, z, z, z)


class State(NamedTuple):
    """Deformed configuration: node positions x (n_nodes, 3) m, nodal rotations R (n_nodes, 3, 3), the
    Lagrange multipliers mu (n_fold, 6) of the fold hinges (hinge force N, hinge moment N m), and the angle
    of attack alpha (rad) of an aeroelastic problem (None for a structural one).

    Rotations are stored as matrices and updated multiplicatively (R <- exp(dtheta) R), so that rotations of
    2 pi and beyond carry no singularity.
    """

    x: jnp.ndarray
    R: jnp.ndarray
    mu: jnp.ndarray
    alpha: Optional[jnp.ndarray] = None


def undeformed_state(beam):
    """The unloaded configuration: x = x0, R = I, mu = 0."""
    n = beam.x0.shape[0]
    return State(beam.x0, jnp.broadcast_to(jnp.eye(3), (n, 3, 3)), jnp.zeros((beam.fold.shape[0], 6)))


def section_frame(tangent, up, twist=0.0):
    """Element frames (..., 3, 3), columns e1, e2, e3: e1 = tangent, e3 = up made orthogonal to e1,
    e2 = e3 x e1, then turned by the geometric `twist` (rad, nose up) about e1. tangent, up: (..., 3). (`up`
    parallel to the tangent is refused by `case.load_case`.)"""
    e1 = tangent / jnp.linalg.norm(tangent, axis=-1, keepdims=True)
    e3 = up - jnp.sum(up * e1, axis=-1, keepdims=True) * e1
    e3 = e3 / jnp.linalg.norm(e3, axis=-1, keepdims=True)
    frame = jnp.stack([e1, jnp.cross(e3, e1), e3], axis=-1)
    return exp_so3(jnp.asarray(twist)[..., None] * e1) @ frame


class Mesh(NamedTuple):
    """A chain of segments meshed into elements: static connectivity (numpy) and traced geometry.

    nodes: (n_nodes, 3); elements: (n_el, 2) int; segment: (n_el,) int segment index of each element;
    fraction: (n_el, 2) arc-length fraction of each element end along its segment ([root, tip] interpolation).
    """

    nodes: np.ndarray
    elements: np.ndarray
    segment: np.ndarray
    fraction: np.ndarray


def mesh_chain(polylines, elements_per_piece):
    """Mesh a chain of polylines (each (k, 3), consecutive ones sharing their end points) into elements.

    elements_per_piece[s]: elements in each straight piece of polyline s. Vectorised over all pieces (the
    index arrays are static), so the traced program does not grow with the number of segments or elements.
    """
    first, starts, piece_segment, element_piece, t0, t1 = [], [], [], [], [], []
    offset = 0  # index of the polyline's first point among all points
    for s, (pts, n_per) in enumerate(zip(polylines, elements_per_piece)):
        first.append(len(piece_segment))
        for p in range(len(pts) - 1):
            element_piece += [len(piece_segment)] * n_per
            t0 += [k / n_per for k in range(n_per)]
            t1 += [(k + 1) / n_per for k in range(n_per)]
            starts.append(offset + p)
            piece_segment.append(s)
        offset += len(pts)
    starts = np.array(starts)
    points = jnp.concatenate([jnp.asarray(pts, dtype=float) for pts in polylines])
    a, b = points[starts], points[starts + 1]  # (n_pieces, 3) the pieces' ends
    piece = jnp.linalg.norm(b - a, axis=1)
    before = jnp.cumsum(piece) - piece  # arc length before each piece, counted from the first segment's root
    first, piece_segment = np.array(first), np.array(piece_segment)
    last = np.append(first[1:], len(piece_segment)) - 1
    arc0 = before - before[first[piece_segment]]  # arc length before each piece within its segment
    length = before[last] + piece[last] - before[first]  # (n_seg,) arc length of each segment
    q, t0, t1 = np.array(element_piece), np.array(t0), np.array(t1)
    nodes = jnp.concatenate([points[:1], a[q] + t1[:, None] * (b[q] - a[q])])
    fraction = (arc0[q][:, None] + np.stack([t0, t1], 1) * piece[q][:, None]) / length[piece_segment[q]][:, None]
    n_el = len(q)
    elements = np.stack([np.arange(n_el), np.arange(1, n_el + 1)], 1)
    return Mesh(nodes, elements, piece_segment[q], fraction)


class Sections(NamedTuple):
    """Per element-end section data (n_el, 2, ...) for the aerodynamics: undeformed chord vectors chord0
    (leading to trailing edge, m: streamwise +x turned by the geometric twist about the beam axis, so ribs are
    parallel to the flow whatever the sweep) and beam position `axis` (fraction of chord from the LE)."""

    chord0: jnp.ndarray
    axis: jnp.ndarray


class Mechanisms(NamedTuple):
    """Shear and twist mechanisms of a case. shear_map (n_shear, n_el): element angle =
    map.T @ mechanism angles (entries +-1: every element of a sheared segment sweeps by the angle, the sign
    making positive move the outboard end downstream); twist_map (n_twist, n_el): entries 1/n over the n
    elements that share a segment's twist. angles in rad; skin/warping stiffness in N m / rad."""

    shear_map: np.ndarray
    shear: np.ndarray
    skin_stiffness: np.ndarray
    twist_map: np.ndarray
    twist: np.ndarray
    warping_stiffness: np.ndarray


@dataclass(frozen=True)
class Model:
    """A case turned into arrays: static topology plus traced beam, sections and loads."""

    topology: Topology
    beam: Beam
    sections: Sections
    loads: Loads
    mesh: Mesh
    mechanisms: Mechanisms


def _ends(value):
    """A [root, tip] distribution (or a constant) as its two end values (2,)."""
    v = jnp.asarray(value, dtype=float)
    return jnp.broadcast_to(v, (2,))


def _along(ends, t):
    """Linear distributions with end values `ends` (n, 2, ...) at arc-length fractions t (n, 2) of their
    segments: (n, 2, ...)."""
    t = t.reshape(t.shape + (1,) * (ends.ndim - 2))
    return ends[:, :1] + (ends[:, 1:] - ends[:, :1]) * t


def _section_stiffness(seg):
    """(2, 6, 6) section stiffness of a segment at its root and tip (linear in between)."""
    if seg.C is not None:
        return jnp.broadcast_to(jnp.asarray(seg.C, dtype=float), (2, 6, 6))
    if seg.missing_stiffness():  # a rigid case: the structure is never solved, any SPD matrix will do
        return jnp.broadcast_to(jnp.eye(6), (2, 6, 6))
    names = ("EA", "GA_chord", "GA_normal", "GJ", "EI_flap", "EI_edge")
    values = jnp.stack([_ends(getattr(seg, n)) for n in names], -1)
    return jnp.einsum("ti,ij->tij", values, jnp.eye(6))


def node_index(index, n_nodes, key):
    """A node index of the case (negative counts from the tip) as 0..n_nodes-1, or a CaseError naming key."""
    from morphjax.case import CaseError

    if not -n_nodes <= index < n_nodes:
        raise CaseError(f"{key}: node {index} out of range (the beam has {n_nodes} nodes, 0..{n_nodes - 1})")
    return index % n_nodes


def build_model(case):
    """Mesh the segment chain of a validated `Case` and gather its arrays into a `Model`.

    Traceable: the case's numbers may be JAX tracers (`morphjax.problem.with_values`); what they are is never
    branched on, so the topology depends only on element counts, node indices and mechanism targets."""
    from morphjax.case import CaseError, segment_points

    polylines, per_piece, prev = [], [], None
    for seg in case.segment:
        pts = segment_points(seg, prev)
        n_pieces = len(pts) - 1
        polylines.append(pts)
        per_piece.append((seg.elements or n_pieces) // n_pieces)
        prev = pts[-1]
    mesh = mesh_chain(polylines, per_piece)
    n_chain = len(mesh.nodes)
    mesh, hinges = _split_hinges(case, mesh)
    n_nodes = len(mesh.nodes)

    # per element, from its segment's root and tip values (linear along the segment's arc length)
    t, of = mesh.fraction, mesh.segment  # of[e]: the segment of element e

    def ends(name):
        return jnp.stack([_ends(getattr(s, name)) for s in case.segment])[of]

    twist = jnp.radians(_along(ends("twist"), t))  # (n_el, 2)
    tangent = mesh.nodes[mesh.elements[:, 1]] - mesh.nodes[mesh.elements[:, 0]]
    up = jnp.stack([jnp.asarray(s.up, dtype=float) for s in case.segment])[of]
    T0 = section_frame(tangent, up, jnp.mean(twist, axis=1))
    C = _along(jnp.stack([_section_stiffness(s) for s in case.segment])[of], t)  # (n_el, 2, 6, 6)
    e1 = tangent / jnp.linalg.norm(tangent, axis=1, keepdims=True)
    chord0 = _along(ends("chord"), t)[:, :, None] * exp_so3(twist[:, :, None] * e1[:, None, :])[..., 0]
    axis = _along(ends("axis"), t)
    l0 = jnp.linalg.norm(tangent, axis=1)

    loads = Loads.zeros(n_nodes)
    for i, load in enumerate(case.load):
        n = node_index(load.node, n_chain, f"load.{i}.node")
        if n == 0:
            raise CaseError(f"load.{i}.node: the root node 0 is clamped; a load there does nothing")
        prefix = "follower_" if load.follower else ""
        loads = loads._replace(**{
            prefix + "force": getattr(loads, prefix + "force").at[n].add(jnp.asarray(load.force, dtype=float)),
            prefix + "moment": getattr(loads, prefix + "moment").at[n].add(jnp.asarray(load.moment, dtype=float))})

    mech = _mechanisms(case, mesh, T0)
    topology = Topology(n_nodes, tuple(map(tuple, mesh.elements.tolist())), hinges=hinges)
    # hinge axis: the undeformed chord direction of the element ending at the master node
    ending = {int(b): e for e, (a, b) in enumerate(mesh.elements)}
    fold_axis = jnp.stack([chord0[ending[m], 1] / jnp.linalg.norm(chord0[ending[m], 1]) for m, _ in hinges]
                          ) if hinges else jnp.zeros((0, 3))
    beam = Beam(mesh.nodes, T0, l0, C, mech.shear_map.T @ mech.shear, mech.twist_map.T @ mech.twist,
                fold_axis, jnp.radians(jnp.asarray([f.angle for f in case.fold], dtype=float)))
    return Model(topology, beam, Sections(chord0, axis), loads, mesh, mech)


def topology_of(case):
    """The static `Topology` of a validated `Case` (raising its CaseErrors), from an abstract trace of
    `build_model` (`jax.eval_shape`): no array is computed, so nothing compiles or runs."""
    found = []
    jax.eval_shape(lambda: found.append(build_model(case).topology))
    return found[0]


def _split_hinges(case, mesh):
    """Give every fold node a collocated slave node (appended) that the outboard elements use instead."""
    from morphjax.case import CaseError

    n_chain = len(mesh.nodes)
    masters, elements = [], mesh.elements.copy()
    for i, fold in enumerate(case.fold):
        m = node_index(fold.node, n_chain, f"fold.{i}.node")
        if m in (0, n_chain - 1):
            raise CaseError(f"fold.{i}.node: a fold needs an interior node, not the {'root' if m == 0 else 'tip'}")
        if m in masters:
            raise CaseError(f"fold.{i}.node: node {m} already has a fold")
        elements[elements[:, 0] == m, 0] = n_chain + len(masters)  # the element leaving the hinge outboard
        masters.append(m)
    nodes = jnp.concatenate([mesh.nodes, mesh.nodes[np.array(masters, dtype=int)]])
    hinges = tuple((m, n_chain + k) for k, m in enumerate(masters))
    return mesh._replace(nodes=nodes, elements=elements), hinges


def _mechanism_elements(mech, key, mesh, n_segments):
    """Element indices a [[shear]] or [[twist]] entry acts on (its segment, or elements = [first, last])."""
    from morphjax.case import CaseError

    n_el = len(mesh.elements)
    if mech.segment is not None:
        if not -n_segments <= mech.segment < n_segments:
            raise CaseError(f"{key}.segment: segment {mech.segment} does not exist (the case has {n_segments})")
        return np.nonzero(mesh.segment == mech.segment % n_segments)[0]
    first, last = mech.elements
    if not 0 <= first <= last < n_el:
        raise CaseError(f"{key}.elements: [{first}, {last}] is not a range of elements 0..{n_el - 1}")
    return np.arange(first, last + 1)


def _mechanisms(case, mesh, T0):
    from morphjax.case import CaseError

    n_el, n_seg = len(mesh.elements), len(case.segment)
    # sweeping back = turning e1 away from e2 where e2 points upstream (-x), towards it where downstream
    sweep_sign = jnp.where(T0[:, 0, 1] > 0.0, 1.0, -1.0)
    shear_on, twist_on = np.zeros((len(case.shear), n_el)), np.zeros((len(case.twist), n_el))
    for on, mechanisms, kind in ((shear_on, case.shear, "shear"), (twist_on, case.twist, "twist")):
        for i, m in enumerate(mechanisms):
            on[i, _mechanism_elements(m, f"{kind}.{i}", mesh, n_seg)] = 1.0
    if np.any(shear_on.sum(0) > 1) or np.any(twist_on.sum(0) > 1):
        raise CaseError("shear/twist: two mechanisms of the same kind act on one element")
    twist_map = twist_on / np.maximum(twist_on.sum(1, keepdims=True), 1.0)

    def numbers(mechanisms, key):
        return jnp.asarray([getattr(m, key) for m in mechanisms], dtype=float)

    return Mechanisms(shear_on * sweep_sign, jnp.radians(numbers(case.shear, "angle")),
                      numbers(case.shear, "skin_stiffness"), jnp.asarray(twist_map),
                      jnp.radians(numbers(case.twist, "angle")), numbers(case.twist, "warping_stiffness"))
