"""The ATR 42 winglet study's numbers from the design problems' output rows (`DesignProblem.outputs`, one dict
of dotted result paths per analysis): per-point drag, RBM, cl range and alpha, the deformed wing's edges, the
actuation moments and the hinge reaction."""

import jax.numpy as jnp
import numpy as np

from morphjax.rotations import exp_so3
from morphjax.studies import atr42

__all__ = ["loads", "point_values", "vector", "wing_shape"]


def vector(outputs, path):
    """The entries path.0, path.1, ... of a `DesignProblem.outputs` row, as a list."""
    keys = sorted((int(k.rsplit(".", 1)[1]), k) for k in outputs if k.rsplit(".", 1)[0] == path)
    return [outputs[k] for _, k in keys]


def point_values(rows):
    """Per-point numbers of a case from its (1 g, dive) output rows."""
    one_g, dive = rows[0::2], rows[1::2]
    cl = [vector(r, "aero.panels.cl") for r in one_g]
    cl_dive = [vector(r, "aero.panels.cl") for r in dive]
    return {"drag": [r["aero.drag"] for r in one_g], "rbm": [r["root.bending_moment"] for r in dive],
            "cl_min": [min(c) for c in cl], "cl_max": [max(c) for c in cl],
            "cl_min_dive": [min(c) for c in cl_dive], "cl_max_dive": [max(c) for c in cl_dive],
            "induced_drag": [r["aero.induced_drag"] for r in one_g],
            "viscous_drag": [r["aero.viscous_drag"] for r in one_g],
            "alpha": [r["alpha"] for r in one_g], "converged": all(r["converged"] for r in rows)}


def _array(row, path, n):
    """The (n, 3) entries path.i.j of an output row, as nested lists."""
    return [[row[f"{path}.{i}.{j}"] for j in range(3)] for i in range(n)]


def wing_shape(row, quick, winglet):
    """Beam line, leading and trailing edge (m) of a deformed wing at its nodes, root to tip, from an output row
    with nodes.position and nodes.rotation: edge = x + (f - axis) R c0, c0 = (chord, 0, 0) the node's
    undeformed streamwise chord. At the fold hinge the winglet's root chord lies on the hinge axis, so the
    chain's node there carries it too."""
    chords = list(atr42.chord(atr42.wing_nodes(quick))) + ([atr42.WINGLET_TAPER * atr42.TIP_CHORD] if winglet else [])
    x = np.array(_array(row, "nodes.position", len(chords)))
    c = np.einsum("nij,nj->ni", np.asarray(exp_so3(jnp.asarray(_array(row, "nodes.rotation", len(chords))))),
                  np.stack([chords, np.zeros(len(chords)), np.zeros(len(chords))], axis=1))
    return {"beam": x.tolist(), "leading_edge": (x - atr42.AXIS * c).tolist(),
            "trailing_edge": (x + (1 - atr42.AXIS) * c).tolist()}


def loads(rows):
    """Actuation moments (N m) and the hinge reaction on the winglet (tip forces, N: in the lift direction
    and along the wing chord, body x; ATR42.md decision 7) from the 1 g output rows of a schedule."""
    out = {k: [] for k in ("fold_moment", "shear_moment", "twist_moment", "tip_force_lift", "tip_force_chord")}
    for r in rows:
        force = np.array(vector(r, "morphing.fold.0.reaction")[:3])
        a = np.radians(r["alpha"])
        for kind in ("fold", "shear", "twist"):
            out[f"{kind}_moment"].append(r[f"morphing.{kind}.0.moment"])
        out["tip_force_lift"].append(float(force @ np.array([-np.sin(a), 0.0, np.cos(a)])))
        out["tip_force_chord"].append(float(force[0]))
    return out
