"""A solved case in the files engineers open: VTK for ParaView (through meshio), CSV tables per node and per
panel, and the wing's geometry for pictures (`morphjax.plot.wing`).

All of it is rebuilt from a case and its result dictionary (DESIGN.md section 5): the full solver state
from the result (`api.start_state`), the panels on it by the lattice's own geometry (eq. 8: c = R c0, a
point at chord fraction f at x + (f - axis) c), the section loads by `structure.assembly.section_loads`.
"""

import tempfile
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.aero.geometry import element_ends
from morphjax.api import start_state
from morphjax.case import load_case
from morphjax.io import write_atomic, write_csv
from morphjax.model import build_model
from morphjax.problem import aero_surface, pitch
from morphjax.structure.assembly import section_loads

__all__ = ["Wing", "wing", "write_vtk", "nodes_csv", "panels_csv", "NODE_COLUMNS", "PANEL_COLUMNS"]

LOADS = ("N", "V_chord", "V_normal", "T", "M_flap", "M_edge")  # the section-load order of C
NODE_COLUMNS = ("node", "x", "y", "z", "dx", "dy", "dz", "rx", "ry", "rz", *LOADS, "twist")
PANEL_COLUMNS = ("panel", "cx", "cy", "cz", "chord", "cl", "lift", "drag", "induced_drag", "viscous_drag", "gamma")


class Wing(NamedTuple):
    """A solved wing as arrays (body frame, m; chain nodes root to tip, panels root to tip).

    x, x0: (n, 3) deformed and undeformed nodes; rotation: (n, 3) rotation vectors (rad); loads: (n, 6)
    section loads at the nodes (`LOADS`, N and N m: the load of the outboard part on the section, in the
    element's corotated frame, e1 along the beam, e3 the section normal, e2 = e3 x e1 (for a right wing
    about -x: the flap moment is minus the root bending moment at the root); a node's row is the section
    just outboard of it, the tip's the last element's end); twist: (n,) nose-up pitch change of the section
    chord (deg, elastic and morphing); panels, panels0: (n_el, 4, 3) deformed and unmorphed undeformed
    corners (leading edge a, b, trailing edge b, a); hinges: (n_fold, 3) deformed hinge positions; chord:
    (n_el,) panel chords (m)."""

    x: np.ndarray
    x0: np.ndarray
    rotation: np.ndarray
    loads: np.ndarray
    twist: np.ndarray
    panels: np.ndarray
    panels0: np.ndarray
    hinges: np.ndarray
    chord: np.ndarray


def _corners(x, R, surface):
    """Panel corners (n_el, 4, 3): LE_a, LE_b, TE_b, TE_a at chord fractions 0 and 1."""
    x_end, c_end = element_ends(x, R, surface)
    axis = surface.axis[..., None]
    le, te = x_end - axis * c_end, x_end + (1.0 - axis) * c_end
    return jnp.stack([le[:, 0], le[:, 1], te[:, 1], te[:, 0]], axis=1)


@partial(jax.jit, static_argnames=("topology", "outboard"))
def _arrays(topology, outboard, beam, state, surface):
    """(node section loads, node twist (deg), deformed and undeformed panel corners, hinge positions)."""
    n, outboard = topology.n_chain, jnp.asarray(outboard, dtype=int)
    ends = section_loads(topology, beam, state)
    loads = jnp.concatenate([ends[outboard, 0], ends[-1:, 1]])
    c0 = jnp.concatenate([surface.chord0[outboard, 0], surface.chord0[-1:, 1]])
    twist = pitch(jnp.einsum("nij,nj->ni", state.R[:n], c0)) - pitch(c0)
    eye = jnp.broadcast_to(jnp.eye(3), (topology.n_nodes, 3, 3))
    hinges = state.x[jnp.asarray([m for m, _ in topology.hinges], dtype=int)].reshape(-1, 3)
    return (loads, jnp.degrees((twist + jnp.pi) % (2 * jnp.pi) - jnp.pi), _corners(state.x, state.R, surface),
            _corners(beam.x0, eye, surface), hinges)


def wing(source, result):
    """The `Wing` of a case (path, dict or `Case`) and its result dictionary."""
    case = load_case(source)
    model = build_model(case)
    topology = model.topology
    master = dict((s, m) for m, s in topology.hinges)
    first = [master.get(a, a) for a, _ in topology.elements]  # the chain node each element starts at
    outboard = tuple(first.index(i) for i in range(topology.n_chain - 1))  # the element just outboard of a node
    surface = aero_surface(case, model)
    loads, twist, panels, panels0, hinges = (np.asarray(a) for a in _arrays(
        topology, outboard, model.beam, start_state(case, model, result), surface))
    return Wing(np.asarray(result["nodes"]["position"]), np.asarray(model.beam.x0)[:topology.n_chain],
                np.asarray(result["nodes"]["rotation"]), loads, twist, panels, panels0, hinges,
                np.mean(np.linalg.norm(np.asarray(surface.chord0), axis=-1), axis=-1))


def write_vtk(path, source, result):
    """The deformed beam (lines) and, with aerodynamics, the lattice panels (quads) as a VTK unstructured
    grid for ParaView (meshio), written atomically. Point data: displacement (m). Cell data: the beam's
    section loads (at each element's inboard end, `LOADS`) and the panels' cl, lift, drags (N) and
    circulation gamma (m^2/s); NaN where an array does not apply to a cell."""
    import meshio

    w = wing(source, result)
    n, n_el = len(w.x), len(w.chord)
    points, displacement = [w.x], [w.x - w.x0]
    cells = [("line", np.stack([np.arange(n - 1), np.arange(1, n)], axis=1))]
    arrays = {"section_loads": [w.loads[:-1]]}
    aero = result.get("aero")
    if aero is not None:
        points.append(w.panels.reshape(-1, 3))
        displacement.append((w.panels - w.panels0).reshape(-1, 3))
        cells.append(("quad", n + np.arange(4 * n_el).reshape(n_el, 4)))
        arrays["section_loads"].append(np.full((n_el, 6), np.nan))
        p = aero["panels"]
        for name, values in (("cl", p["cl"]), ("lift", p["lift"]), ("induced_drag", p["induced_drag"]),
                             ("viscous_drag", p["viscous_drag"]), ("gamma", p["gamma"])):
            arrays[name] = [np.full(n - 1, np.nan), np.asarray(values, dtype=float)]
    mesh = meshio.Mesh(np.concatenate(points), cells, point_data={"displacement": np.concatenate(displacement)},
                       cell_data=arrays)

    with tempfile.TemporaryDirectory() as tmp:  # meshio writes to a file name; the target is written atomically
        meshio.write(Path(tmp) / "wing.vtu", mesh, file_format="vtu")
        data = (Path(tmp) / "wing.vtu").read_bytes()
    return write_atomic(path, lambda f: f.write(data))


def nodes_csv(path, source, result):
    """One row per chain node, root to tip (`NODE_COLUMNS`: m, rad, N, N m, deg), written atomically."""
    w = wing(source, result)
    rows = [[i, *map(repr, map(float, np.concatenate([w.x[i], w.x[i] - w.x0[i], w.rotation[i], w.loads[i],
                                                       [w.twist[i]]])))] for i in range(len(w.x))]
    return write_csv(path, NODE_COLUMNS, rows)


def panels_csv(path, source, result):
    """One row per lattice panel of the modelled wing, root to tip (`PANEL_COLUMNS`: m, N, m^2/s), written
    atomically; drag = induced + viscous."""
    if result.get("aero") is None:
        raise ValueError("panels: a structural case has no panels ([flight] is missing)")
    w = wing(source, result)
    p = result["aero"]["panels"]
    rows = []
    for i in range(len(w.chord)):
        di, dv = float(p["induced_drag"][i]), float(p["viscous_drag"][i])
        values = [*p["center"][i], w.chord[i], p["cl"][i], p["lift"][i], di + dv, di, dv, p["gamma"][i]]
        rows.append([i, *map(repr, map(float, values))])
    return write_csv(path, PANEL_COLUMNS, rows)
