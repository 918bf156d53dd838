"""First-order optimality (KKT) residual of  min f(x)  s.t.  g(x) <= 0,  xmin <= x <= xmax."""

import jax.numpy as jnp

__all__ = ["kkt_residual"]


def kkt_residual(x, lam, df, dg, g, xmin, xmax):
    """Max-norm KKT residual; zero exactly at a KKT point with multipliers lam >= 0.

    With the Lagrangian gradient in normalised variables G = (df + dg^T lam)(xmax - xmin) and t =
    (x - xmin)/(xmax - xmin), the bound multipliers are G^+ (lower) and G^- (upper), so stationarity holds by
    construction and what remains is complementarity: r_x = G^+ t + G^- (1 - t), i.e. |G| times the distance
    to the bound that G points at (|G|/2 or more at an interior point, the products xsi (x - xmin),
    eta (xmax - x) of Svanberg's KKT check near a bound).  For the constraints: feasibility max(g, 0) and
    complementarity |lam g|.  Returns the largest entry (units of f, and of g for the violation), so scale f
    and g to O(1) for a meaningful tolerance.  x, df, xmin, xmax: (n,); lam, g: (m,); dg: (m, n).
    """
    width = xmax - xmin
    t = jnp.clip((x - xmin) / width, 0.0, 1.0)
    grad = (df + dg.T @ lam) * width
    r_x = jnp.where(grad > 0.0, grad * t, -grad * (1.0 - t))
    r_g = jnp.maximum(jnp.maximum(g, 0.0), jnp.abs(lam * g))
    return jnp.maximum(jnp.max(r_x), jnp.max(r_g, initial=0.0))
