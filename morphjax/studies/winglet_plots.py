"""PNG analogues of paper Figs. 12-26 (the ATR 42 morphing-winglet study) from its results dictionary.

Built on `matplotlib.figure.Figure` objects directly, never pyplot or `matplotlib.use`: a library must not
choose the user's backend. Every figure of a quantity over the flight has the flight point (1-based) on its
x axis with the mission phases shaded; energies per transition are bars at the point each transition arrives at.
"""

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from morphjax.io import write_atomic
from morphjax.studies.winglet_report import FIGURES
from morphjax.studies.winglet_results import CASES, LABELS, WINGLETS, check_results, phase

__all__ = ["ANGLE_LABELS", "BOUNDS", "DPI", "MEASURES", "PHASE_COLORS", "STYLE", "write_figures"]

STYLE = {"original": {"color": "0.3", "ls": "-", "marker": "o", "ms": 3},
         "morphing": {"color": "C0", "ls": "-", "marker": "x", "lw": 1.8},
         "fixed_flight": {"color": "C1", "ls": "--", "marker": "s", "ms": 3},
         "fixed_cruise": {"color": "C2", "ls": "-.", "marker": "^", "ms": 3}}
PHASE_COLORS = {"climb": "#dfeaf7", "cruise": "#e6f2df", "descent": "#fbe8d8", "hold": "#ece2f4"}
MEASURES = {"work": ("net work", "C0"), "clipped": ("clipped per transition", "C1"),
            "energy": ("non-regenerative", "C3")}
ANGLE_LABELS = ("fold angle (deg, + = up)", "shear angle (deg, + = sweep back)", "twist angle (deg, + = nose up)")
BOUNDS = (90.0, 60.0, 57.0)  # paper Table 4, deg
DPI = 120


def _figure(rows=1, cols=1, size=(7.0, 4.0)):
    """A Figure with constrained layout and a 2-D array of axes."""
    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def _flight_axis(ax, mission, extra=()):
    """Shade and name the mission phases behind flight points 1..n; integer ticks (plus `extra` labels after n)."""
    n, start = len(mission), 0
    for k in range(1, n + 1):
        if k == n or phase(mission[k]) != phase(mission[start]):
            name = phase(mission[start])
            ax.axvspan(start + 0.5, k + 0.5, color=PHASE_COLORS.get(name, "0.93"), zorder=0, lw=0)
            ax.text((start + k + 1) / 2, 0.98, name, transform=ax.get_xaxis_transform(), ha="center", va="top",
                    fontsize=7, color="0.35")
            start = k
    ticks = list(range(1, n + 1 + len(extra)))
    ax.set_xticks(ticks, [str(t) for t in range(1, n + 1)] + list(extra), fontsize=7 if n > 12 else 9)
    ax.set_xlim(0.5, n + len(extra) + 0.5)
    ax.margins(y=0.18)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_xlabel("flight point")


def _cases(ax, results, key, cases=CASES, scale=1.0):
    """One line per case of the per-point list `cases.<case>.<key>` (times `scale`)."""
    x = np.arange(1, len(results["mission"]) + 1)
    for c in cases:
        ax.plot(x, scale * np.asarray(results["cases"][c][key], float), label=LABELS[c], **STYLE[c])


def _wing3d(ax, shapes, k, ymin):
    """Beam line (nodes as dots), panel outline and chordwise panel edges of every case at point k, y >= ymin."""
    for c in CASES:
        shape = shapes.get(c, {}).get(str(k))
        if shape is None:
            continue
        beam, le, te = (np.asarray(shape[s], float) for s in ("beam", "leading_edge", "trailing_edge"))
        beam, keep = beam[beam[:, 1] >= ymin], le[:, 1] >= ymin
        le, te = le[keep], te[keep]
        style = STYLE[c]
        ax.plot(*beam.T, color=style["color"], ls=style["ls"], marker=".", ms=4, lw=1.4, label=LABELS[c])
        ax.plot(*np.concatenate([le, te[::-1], le[:1]]).T, color=style["color"], lw=0.8, alpha=0.8)
        for a, b in zip(le, te):
            ax.plot(*np.stack([a, b]).T, color=style["color"], lw=0.4, alpha=0.6)


def _fig12(results):
    """Fig. 12: the deformed 1 g wing with its winglet at a few points, whole wing and tip close-up, in 3-D."""
    shapes = results["shapes"]
    points = sorted({int(k) for c in shapes.values() for k in c})[:4]
    fig = Figure(figsize=(10.0, 3.3 * max(len(points), 1) + 0.5), layout="constrained")
    tip = 0.5 * results["wing"]["span"]
    for row, k in enumerate(points):
        m = results["mission"][k]
        for col, ymin in enumerate((-1.0, tip - 2.0)):
            ax = fig.add_subplot(len(points), 2, 2 * row + col + 1, projection="3d")
            _wing3d(ax, shapes, k, ymin)
            ax.set(xlim=(-1.5, 3.0), ylim=(max(ymin, 0.0), tip + 1.0), zlim=(-1.6, 1.6))
            ax.set_aspect("equal")
            ax.view_init(elev=20, azim=-120)
            ax.set_xlabel("x (m)", fontsize=7)
            ax.set_ylabel("y (m)", fontsize=7)
            ax.set_zlabel("z (m)", fontsize=7)
            ax.tick_params(labelsize=6)
            for axis in (ax.xaxis, ax.zaxis):
                axis.set_major_locator(MaxNLocator(4))
            ax.set_title(f"point {k + 1} ({m['phase']}, {m['mass']:.0f} kg){', tip' if col else ''}", fontsize=9)
    if not points:
        fig.text(0.5, 0.5, "no shapes in results", ha="center")
    else:
        fig.legend(*fig.axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=8)
    fig.suptitle("Fig. 12: wing with winglet, deformed at 1 g (beam line and nodes, panel outline)", fontsize=10)
    return fig


def _fig13(results):
    """Fig. 13: mission data, crosses at the flight points."""
    mission = results["mission"]
    x = np.arange(1, len(mission) + 1)
    fig, axes = _figure(2, 2, (10.0, 6.5))
    panels = [("(a) altitude", "altitude (m)", [("altitude", "altitude", 1.0)]),
              ("(b) aircraft mass", "mass (kg)", [("mass", "mass", 1.0)]),
              ("(c) flight speed", "speed (m/s)", [("eas", "EAS", 1.0), ("tas", "TAS", 1.0)]),
              ("(d) dive speed", "speed (m/s)", [("dive_eas", "dive EAS", 1.0), ("dive_tas", "dive TAS", 1.0)])]
    for ax, (title, ylabel, series) in zip(axes.flat, panels):
        for i, (key, label, scale) in enumerate(series):
            ax.plot(x, [scale * m[key] for m in mission], color=("k", "C0")[i], marker="x", ms=6, lw=1, label=label)
        _flight_axis(ax, mission)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        if len(series) > 1:
            ax.legend(fontsize=8, loc="center left")
    fig.suptitle("Fig. 13: ATR 42-300 mission", fontsize=11)
    return fig


def _lines(results, title, ylabel, key=None, cases=CASES, scale=1.0, draw=None):
    """A per-point figure: one line per case of `key` and/or a custom `draw(ax)`."""
    fig, axes = _figure()
    ax = axes[0, 0]
    if key:
        _cases(ax, results, key, cases, scale)
    if draw:
        draw(ax)
    _flight_axis(ax, results["mission"])
    ax.set_title(title, fontsize=10)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    return fig


def _fig14(results):
    """Fig. 14: the original wing's 1 g drag, with its induced and viscous parts."""
    def draw(ax):
        x = np.arange(1, len(results["mission"]) + 1)
        parts = (("drag", "total", "-"), ("induced_drag", "induced", ":"), ("viscous_drag", "viscous", "--"))
        for key, label, ls in parts:
            ax.plot(x, results["cases"]["original"][key], color="0.2", ls=ls, marker="x" if key == "drag" else None,
                    lw=1.6 if key == "drag" else 1.0, label=label)
    return _lines(results, "Fig. 14: drag of the original wing at 1 g", "drag (N)", draw=draw)


def _fig15(results):
    """Fig. 15: drag of the three winglets relative to the original wing, thick dashed zero line."""
    fig, axes = _figure()
    ax, d0 = axes[0, 0], np.asarray(results["cases"]["original"]["drag"], float)
    x = np.arange(1, len(d0) + 1)
    for c in WINGLETS:
        ax.plot(x, 100 * (np.asarray(results["cases"][c]["drag"], float) / d0 - 1), label=LABELS[c], **STYLE[c])
    ax.axhline(0.0, color="k", ls="--", lw=2.5, label="original wing")
    _flight_axis(ax, results["mission"])
    ax.set_title("Fig. 15: relative drag of the optimised winglets", fontsize=10)
    ax.set_ylabel("drag change against the original (%)")
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    return fig


def _fig16(results):
    """Fig. 16: 2.5 g dive root bending moment against its bound (thick dashed) and the per-point variant."""
    def draw(ax):
        x = np.arange(1, len(results["mission"]) + 1)
        ax.axhline(results["rbm_allow"], color="k", ls="--", lw=2.5, label="bound RBM_allow")
        ax.plot(x, results["rbm_allow_per_point"], color="k", ls=":", lw=1, label="per-point bound (sensitivity)")
    return _lines(results, "Fig. 16: root bending moment at dive speed, n = 2.5", "root bending moment (N m)",
                  "rbm", draw=draw)


def _angle(results, i):
    """Figs. 17-19: angle i (fold, shear, twist) of the morphing schedule and of the two fixed winglets."""
    def draw(ax):
        x = np.arange(1, len(results["mission"]) + 1)
        values = []
        for c in WINGLETS:
            values += [a[i] for a in results["cases"][c]["angles"]]
            ax.plot(x, [a[i] for a in results["cases"][c]["angles"]], label=LABELS[c], **STYLE[c])
        span = max(max(values) - min(values), 10.0)
        for bound in (-BOUNDS[i], BOUNDS[i]):
            if min(values) - 0.3 * span <= bound <= max(values) + 0.3 * span:
                ax.axhline(bound, color="0.4", ls=":", lw=1.2)
                ax.text(0.6, bound, " bound", va="bottom", fontsize=7, color="0.4")
    return _lines(results, f"Fig. {17 + i}: {ANGLE_LABELS[i].split(' (')[0]} of the winglets", ANGLE_LABELS[i],
                  draw=draw)


def _loads(results, number, panels):
    """Figs. 20, 22, 24: morphing-winglet tip forces and actuation moments per point, stacked panels."""
    fig, axes = _figure(len(panels), 1, (7.0, 1.2 + 2.8 * len(panels)))
    x = np.arange(1, len(results["mission"]) + 1)
    for ax, (key, title, ylabel) in zip(axes[:, 0], panels):
        ax.plot(x, results["loads"][key], label=LABELS["morphing"], **STYLE["morphing"])
        ax.axhline(0.0, color="0.5", lw=0.8)
        _flight_axis(ax, results["mission"])
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
    fig.suptitle(f"Fig. {number}: morphing winglet at 1 g", fontsize=11)
    return fig


def _energy(results, number, mechanism, title, extra=None):
    """Figs. 21, 23, 25, 26: actuation energy per transition, the three measures as grouped bars."""
    fig, axes = _figure(size=(8.0, 4.0))
    ax, act = axes[0, 0], results["actuation"][mechanism]
    x = np.arange(1, len(results["transitions"]) + 1)
    for j, (measure, (label, color)) in enumerate(MEASURES.items()):
        total = act["total_" + measure]
        ax.bar(x + 0.27 * (j - 1), act[measure], width=0.27, color=color, label=f"{label} (total {total:.4g} N m)")
    if extra:
        extra(ax, x)
    ax.axhline(0.0, color="0.3", lw=0.8)
    _flight_axis(ax, results["mission"], extra=("land.",))
    ax.set_xlabel("transition into flight point (1: from the straight take-off shape; land.: back to straight)")
    ax.set_title(f"Fig. {number}: {title}", fontsize=10)
    ax.set_ylabel("energy per transition (N m)")
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    return fig


def _fig26(results):
    """Fig. 26: shear energy with the skin stiffness, the paper-fit stiffness as a sensitivity (markers)."""
    paper = results["actuation"]["shear_with_skin_paper"]

    def extra(ax, x):
        ax.plot(x + 0.27, paper["energy"], "kx", ms=7,
                label=f"non-regenerative, paper-fit k = {paper['skin_stiffness']:.3g} N m/rad "
                      f"(total {paper['total_energy']:.4g} N m)")
    k = results["actuation"]["shear_with_skin"]["skin_stiffness"]
    return _energy(results, 26, "shear_with_skin", f"shear energy with skin stiffness k = {k:.3g} N m/rad", extra)


def write_figures(results, directory):
    """Write the 15 PNG figures (paper Figs. 12-26) into `directory`/figures; return their paths.

    `results` follows notes/winglet_results_schema.md (checked first by `check_results`); units as there.
    """
    check_results(results)
    folder = Path(directory) / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    makers = {12: _fig12, 13: _fig13, 14: _fig14, 15: _fig15, 16: _fig16,
              17: lambda r: _angle(r, 0), 18: lambda r: _angle(r, 1), 19: lambda r: _angle(r, 2),
              20: lambda r: _loads(r, 20, [("tip_force_lift", "(a) winglet tip force in lift direction", "force (N)"),
                                           ("fold_moment", "(b) fold actuation moment", "moment (N m)")]),
              21: lambda r: _energy(r, 21, "fold", "fold energy"),
              22: lambda r: _loads(r, 22, [("tip_force_chord", "(a) winglet tip force, chordwise", "force (N)"),
                                           ("shear_moment", "(b) shear actuation moment", "moment (N m)")]),
              23: lambda r: _energy(r, 23, "shear", "shear energy (no skin stiffness)"),
              24: lambda r: _loads(r, 24, [("twist_moment", "twist actuation moment", "moment (N m)")]),
              25: lambda r: _energy(r, 25, "twist", "twist energy"), 26: _fig26}
    paths = []
    for number, (name, _) in FIGURES.items():
        buffer = io.BytesIO()
        makers[number](results).savefig(buffer, format="png", dpi=DPI)
        paths.append(write_atomic(folder / name, lambda f, data=buffer.getvalue(): f.write(data)))
    return paths
