"""Matplotlib figures of what an engineer looks at: the deformed wing, deformed shapes, spanwise distributions.

Built on `matplotlib.figure.Figure` directly, never pyplot or `matplotlib.use`: importing morphjax leaves the
host's plotting backend alone. PNG files are written atomically (`morphjax.io`)."""

import io

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from morphjax.io import write_atomic

__all__ = ["deformed_shapes", "spanwise", "xy", "wing"]


def _save(fig, path, dpi=130):
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return write_atomic(path, lambda f: f.write(buffer.getvalue()))


def deformed_shapes(shapes, path, title="Deformed shapes", axes=(1, 2), labels=("y (m)", "z (m)")):
    """Plot node polylines: shapes = [(label, (n, 3) positions, style dict)], projected on `axes`."""
    fig = Figure(figsize=(6.5, 5), layout="tight")
    ax = fig.add_subplot()
    for label, x, style in shapes:
        x = np.asarray(x)
        ax.plot(x[:, axes[0]], x[:, axes[1]], label=label, **style)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return _save(fig, path)


def spanwise(curves, path, title, ylabels):
    """Spanwise distributions on stacked axes: curves = [(label, span (n,), [values per axis], style)]."""
    fig = Figure(figsize=(6.5, 2.6 * len(ylabels)), layout="tight")
    axes = fig.subplots(len(ylabels), 1, sharex=True, squeeze=False)[:, 0]
    for label, span, values, style in curves:
        for ax, v in zip(axes, values):
            if v is not None:
                ax.plot(span, v, label=label, **style)
    for ax, ylabel in zip(axes, ylabels):
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("span y (m)")
    return _save(fig, path)


def xy(curves, path, title, xlabel, ylabel):
    """Simple x-y plot: curves = [(label, x, y, style)]."""
    fig = Figure(figsize=(6.5, 4.2), layout="tight")
    ax = fig.add_subplot()
    for label, x, y, style in curves:
        ax.plot(x, y, label=label, **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def wing(path, source, result, title=None):
    """The solved wing: in 3-D the deformed panels coloured by section cl over the undeformed (unmorphed)
    wing as a ghost, the beam line and the fold hinges; beside it the spanwise lift per unit span (N/m),
    the section twist (deg, elastic and morphing) and the flap bending moment (N m, positive with lift up;
    minus the section-frame M_flap of `export.Wing.loads`). A structural case shows the beam alone."""
    from morphjax.export import wing as solved_wing

    w = solved_wing(source, result)
    aero = result.get("aero")
    fig = Figure(figsize=(12, 6.5), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(1.5, 1))
    ax = fig.add_subplot(grid[:, 0], projection="3d", computed_zorder=False)  # drawn in order: beam over panels
    ax.add_collection3d(Poly3DCollection(w.panels0, facecolors=(0.6, 0.6, 0.6, 0.25), edgecolors=(0.4, 0.4, 0.4, 0.6),
                                         linewidths=0.4))
    if aero is not None:
        cl = np.asarray(aero["panels"]["cl"], dtype=float)
        colours = ScalarMappable(Normalize(cl.min(), cl.max() if cl.max() > cl.min() else cl.min() + 1e-9), "viridis")
        ax.add_collection3d(Poly3DCollection(w.panels, facecolors=colours.to_rgba(cl), edgecolors="k", linewidths=0.3))
        fig.colorbar(colours, ax=ax, shrink=0.6, pad=0.08, label="section cl")
    ax.add_collection3d(Line3DCollection([w.x0], colors="0.5", linestyles="--", linewidths=1.0))
    ax.plot(*w.x.T, "-o", color="C3", markersize=2.5, linewidth=1.5, label="beam (deformed)")
    if len(w.hinges):
        ax.scatter(*w.hinges.T, s=60, marker="D", color="C1", depthshade=False, label="fold hinge")
    points = np.concatenate([w.x, w.x0, w.panels.reshape(-1, 3), w.panels0.reshape(-1, 3)])
    centre, half = 0.5 * (points.max(0) + points.min(0)), 0.5 * (points.max(0) - points.min(0)).max()
    for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        set_lim(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-130)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(title or result.get("title") or "deformed wing")
    span = w.x[:, 1]
    lift_ax, twist_ax, moment_ax = (fig.add_subplot(grid[i, 1]) for i in range(3))
    if aero is not None:
        width = np.linalg.norm((w.panels[:, 1] - w.panels[:, 0])[:, 1:], axis=1)
        centre_y = np.asarray(aero["panels"]["center"], dtype=float)[:, 1]
        lift_ax.plot(centre_y, np.asarray(aero["panels"]["lift"], dtype=float) / width, "-o", markersize=3)
    lift_ax.set_ylabel("lift (N/m)")
    twist_ax.plot(span, w.twist, "-o", markersize=3, color="C2")
    twist_ax.set_ylabel("twist (deg)")
    moment_ax.plot(span, -w.loads[:, 4], "-o", markersize=3, color="C3")
    moment_ax.set_ylabel("bending moment (N m)")
    moment_ax.set_xlabel("span y (m)")
    for a in (lift_ax, twist_ax, moment_ax):
        a.grid(True, alpha=0.3)
    return _save(fig, path)
