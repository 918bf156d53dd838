"""The problem every optimiser of this package sees: checked inputs and scaled function values.

Problem:  min f(x)  s.t.  g_i(x) <= 0 (i = 1..m),  lower <= x <= upper (finite bounds),
given ``fun(x, *args) -> (f, g, df_dx, dg_dx)`` with shapes (), (m,), (n,), (m, n).  The optimisers work on
the scaled functions f_scale f and g_scale g (choose them so both are O(1)-O(100) near the optimum, as
Svanberg advises); results are reported unscaled (``unscale``).  Each function takes the array module ``xp``
(numpy on a host loop, jax.numpy inside jit).
"""

from typing import NamedTuple

import jax
import numpy as np

__all__ = ["Values", "check_problem", "normalise", "scales", "unscale"]


class Values(NamedTuple):
    """Scaled function values and gradients at one point, and whether all of them are finite."""

    f: jax.Array
    g: jax.Array
    df: jax.Array
    dg: jax.Array
    finite: jax.Array


def check_problem(x0, bounds):
    """x0 (n,) and bounds (lower, upper), each a scalar or (n,), as float64 numpy arrays; x0 clipped into
    the box.  Raises ValueError on bad shapes, non-finite or empty bounds."""
    x0 = np.atleast_1d(np.asarray(x0, dtype=np.float64))
    if x0.ndim != 1:
        raise ValueError(f"x0 must be a vector, got shape {x0.shape}")
    try:
        lower, upper = bounds
    except (TypeError, ValueError):
        raise ValueError("bounds must be a pair (lower, upper) of scalars or (n,) arrays") from None
    n = x0.shape[0]
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), (n,)).copy()
    upper = np.broadcast_to(np.asarray(upper, dtype=np.float64), (n,)).copy()
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError("MMA needs finite bounds on every variable (they set the asymptotes and moves)")
    if np.any(upper <= lower):
        raise ValueError("every upper bound must exceed its lower bound")
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be finite")
    return np.clip(x0, lower, upper), lower, upper


def scales(f_scale, g_scale, m, xp):
    """(f_scale (), g_scale (max(m, 1),)) as float64 arrays of ``xp``."""
    fs = xp.asarray(f_scale, dtype=xp.float64)
    gs = xp.broadcast_to(xp.asarray(g_scale, dtype=xp.float64), (max(m, 1),))
    return fs, gs


def normalise(out, n, f_scale, g_scale, xp):
    """(f, g, df, dg) from the user's fun -> (scaled ``Values``, m); m = 0 becomes one inactive dummy
    constraint g = -1 with zero gradient (the subproblem needs m >= 1)."""
    f, g, df, dg = out
    f = xp.reshape(xp.asarray(f, dtype=xp.float64), ())
    g = xp.reshape(xp.asarray(g, dtype=xp.float64), (-1,))
    m = g.shape[0]
    df = xp.reshape(xp.asarray(df, dtype=xp.float64), (n,))
    if m == 0:
        g = -xp.ones(1, dtype=xp.float64)
        dg = xp.zeros((1, n), dtype=xp.float64)
    else:
        dg = xp.reshape(xp.asarray(dg, dtype=xp.float64), (m, n))
    fs, gs = scales(f_scale, g_scale, m, xp)
    f, df, g, dg = fs * f, fs * df, gs * g, gs[:, None] * dg
    finite = (
        xp.isfinite(f) & xp.all(xp.isfinite(g)) & xp.all(xp.isfinite(df)) & xp.all(xp.isfinite(dg))
    )
    return Values(f, g, df, dg, finite), m


def unscale(f, g, lam, m, f_scale, g_scale, xp):
    """The user's f, g (m,) and multipliers lam (m,) from the scaled ones (lam_user = lam g_scale / f_scale)."""
    fs, gs = scales(f_scale, g_scale, m, xp)
    return f / fs, (g / gs)[:m], (lam * gs / fs)[:m]
