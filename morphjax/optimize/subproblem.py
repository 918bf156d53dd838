"""The MMA/GCMMA convex subproblem and its primal-dual interior-point solution (pure JAX).

At the iterate x^k with asymptotes l < x^k < u, every function f_i (i = 0 the objective, 1..m the
constraints) is replaced by the convex separable approximation of Svanberg's 2007 notes ("MMA and GCMMA",
the MMA approximating functions; GCMMA's form with rho as in Svanberg 2002)

    f~_i(x) = sum_j p_ij / (u_j - x_j) + q_ij / (x_j - l_j) + r_i,
    p_ij = (u_j - x_j^k)^2 (1.001 (df_i/dx_j)^+ + 0.001 (df_i/dx_j)^- + rho_i / (xmax_j - xmin_j)),
    q_ij = (x_j^k - l_j)^2 (0.001 (df_i/dx_j)^+ + 1.001 (df_i/dx_j)^- + rho_i / (xmax_j - xmin_j)),
    r_i  = f_i(x^k) - sum_j (p_ij / (u_j - x_j^k) + q_ij / (x_j^k - l_j)),

which matches f_i and its gradient at x^k and is convex (plain MMA takes rho_i = 1e-5; GCMMA raises rho_i
until the approximation is conservative).  The subproblem, with Svanberg's elastic variables y >= 0, z >= 0,

    min  f~_0(x) + a0 z + sum_i (c_i y_i + d_i y_i^2 / 2)
    s.t. f~_i(x) - a_i z - y_i <= 0,   alpha <= x <= beta,   y >= 0,  z >= 0,

is strictly convex and always feasible.  It is solved by a primal-dual interior-point method on its
perturbed KKT conditions (the scheme of Svanberg's ``subsolv``, described in the 2007 notes): Newton steps
on the residual with the complementarity products set to eps, a fraction-to-the-boundary step, a
backtracking line search on the residual norm, and eps reduced tenfold each time the residual falls
below 0.9 eps.  The Newton system is reduced to m x m (plus a scalar Schur complement for z) when m < n,
else to (n+1) x (n+1); both are symmetric positive definite (Cholesky).  Every loop is a
``lax.while_loop`` with a fixed cap, so the solve jits and vmaps.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Approximation", "Elastic", "SubSolution", "approximation", "approximation_values", "solve_subproblem"]


class Approximation(NamedTuple):
    """Convex separable approximation at x^k: f~_0 = sum p0/(u-x) + q0/(x-l) + r0, constraints
    sum_j P_ij/(u_j-x_j) + Q_ij/(x_j-l_j) <= b_i (b = -r), on the box alpha <= x <= beta."""

    low: jax.Array  # (n,) lower asymptotes l
    upp: jax.Array  # (n,) upper asymptotes u
    alpha: jax.Array  # (n,) subproblem lower bounds
    beta: jax.Array  # (n,) subproblem upper bounds
    p0: jax.Array  # (n,)
    q0: jax.Array  # (n,)
    r0: jax.Array  # ()
    P: jax.Array  # (m, n)
    Q: jax.Array  # (m, n)
    b: jax.Array  # (m,)


class SubSolution(NamedTuple):
    """Primal-dual solution of the subproblem: x, y, z; multipliers lam (constraints), xsi/eta (alpha/beta
    bounds), mu (y >= 0), zet (z >= 0); slacks s; iterations used and the final residual (max norm)."""

    x: jax.Array
    y: jax.Array
    z: jax.Array
    lam: jax.Array
    xsi: jax.Array
    eta: jax.Array
    mu: jax.Array
    zet: jax.Array
    s: jax.Array
    iterations: jax.Array
    residual: jax.Array


class Elastic(NamedTuple):
    """Coefficients of the elastic terms a0 z + sum(c y + d y^2/2) and of the a_i z shifts (Svanberg 2007)."""

    a0: jax.Array  # ()
    a: jax.Array  # (m,)
    c: jax.Array  # (m,)
    d: jax.Array  # (m,)


def approximation(x, f, g, df, dg, low, upp, xmin, xmax, rho0, rho, albefa=0.1, move=0.5):
    """MMA approximation at x (eqs. in the module docstring) and the subproblem box.

    alpha = max(xmin, l + albefa (x - l), x - move (xmax - xmin)),
    beta  = min(xmax, u - albefa (u - x), x + move (xmax - xmin)).
    x, df, low, upp, xmin, xmax: (n,); f, rho0: (); g, rho: (m,); dg: (m, n).
    """
    xmami = jnp.maximum(xmax - xmin, 1e-5)
    alpha = jnp.maximum(jnp.maximum(low + albefa * (x - low), x - move * xmami), xmin)
    beta = jnp.minimum(jnp.minimum(upp - albefa * (upp - x), x + move * xmami), xmax)
    ux1 = upp - x
    xl1 = x - low
    ux2 = ux1 * ux1
    xl2 = xl1 * xl1

    def pq(grad, r):
        plus = jnp.maximum(grad, 0.0)
        minus = jnp.maximum(-grad, 0.0)
        reg = r / xmami
        p = ux2 * (1.001 * plus + 0.001 * minus + reg)
        q = xl2 * (0.001 * plus + 1.001 * minus + reg)
        return p, q

    p0, q0 = pq(df, rho0)
    P, Q = pq(dg, rho[:, None])
    r0 = f - jnp.sum(p0 / ux1 + q0 / xl1)
    b = -(g - (P / ux1 + Q / xl1).sum(axis=1))
    return Approximation(low, upp, alpha, beta, p0, q0, r0, P, Q, b)


def approximation_values(ap: Approximation, x):
    """Values f~_0(x) () and f~_i(x) (m,) of the approximation (the conservativeness test of GCMMA)."""
    ux = ap.upp - x
    xl = x - ap.low
    f0 = jnp.sum(ap.p0 / ux + ap.q0 / xl) + ap.r0
    fi = (ap.P / ux + ap.Q / xl).sum(axis=1) - ap.b
    return f0, fi


def _pieces(ap, w):
    """Shared terms of the residual and of the Newton system at the primal-dual point w."""
    x, y, z, lam, xsi, eta, mu, zet, s = w
    ux1 = ap.upp - x
    xl1 = x - ap.low
    ux2 = ux1 * ux1
    xl2 = xl1 * xl1
    plam = ap.p0 + ap.P.T @ lam
    qlam = ap.q0 + ap.Q.T @ lam
    gvec = ap.P @ (1.0 / ux1) + ap.Q @ (1.0 / xl1)
    dpsidx = plam / ux2 - qlam / xl2
    return ux1, xl1, ux2, xl2, plam, qlam, gvec, dpsidx


def _residual(ap, el, w):
    """KKT residual of the subproblem with the complementarity products unperturbed (eps = 0); the
    perturbed residual is this minus eps on its last 2n + 2m + 1 entries (``_perturbed``)."""
    x, y, z, lam, xsi, eta, mu, zet, s = w
    _, _, _, _, _, _, gvec, dpsidx = _pieces(ap, w)
    parts = [
        dpsidx - xsi + eta,
        el.c + el.d * y - mu - lam,
        jnp.atleast_1d(el.a0 - zet - el.a @ lam),
        gvec - el.a * z - y + s - ap.b,
        xsi * (x - ap.alpha),
        eta * (ap.beta - x),
        mu * y,
        jnp.atleast_1d(zet * z),
        lam * s,
    ]
    return jnp.concatenate(parts)


def _perturbed(r, epsi, n, m):
    """Residual at eps from the eps = 0 residual r: the complementarity products minus eps."""
    k = n + 2 * m + 1
    return r - epsi * (jnp.arange(r.shape[0]) >= k)


def _spd_solve(A, B):
    """A^-1 B for symmetric positive definite A (Cholesky; cheaper to compile than LU)."""
    L = jax.lax.linalg.cholesky(A, symmetrize_input=False)
    tri = jax.lax.linalg.triangular_solve
    Y = tri(L, B, left_side=True, lower=True)
    return tri(L, Y, left_side=True, lower=True, transpose_a=True)


def _newton_direction(ap, el, w, epsi):
    """Newton direction of the perturbed KKT system, eliminated to the smaller of the two reduced systems."""
    x, y, z, lam, xsi, eta, mu, zet, s = w
    m, n = ap.P.shape
    ux1, xl1, ux2, xl2, plam, qlam, gvec, dpsidx = _pieces(ap, w)
    xa = x - ap.alpha
    bx = ap.beta - x
    GG = ap.P / ux2 - ap.Q / xl2  # d gvec / dx, (m, n)
    delx = dpsidx - epsi / xa + epsi / bx
    dely = el.c + el.d * y - lam - epsi / y
    delz = el.a0 - el.a @ lam - epsi / z
    dellam = gvec - el.a * z - y - ap.b + epsi / lam
    diagx = 2.0 * (plam / (ux2 * ux1) + qlam / (xl2 * xl1)) + xsi / xa + eta / bx
    diagy = el.d + mu / y
    diaglamyi = s / lam + 1.0 / diagy
    dellamyi = dellam + dely / diagy
    # Both reduced matrices are symmetric positive definite.
    if m < n:  # unknowns (dlam, dz); dz by the Schur complement of A = diag(diaglamyi) + GG D_x^-1 GG^T
        A = jnp.diag(diaglamyi) + (GG / diagx) @ GG.T
        r1 = dellamyi - GG @ (delx / diagx)
        sol = _spd_solve(A, jnp.stack([r1, el.a], axis=1))
        dz = (el.a @ sol[:, 0] - delz) / (el.a @ sol[:, 1] + zet / z)
        dlam = sol[:, 0] - sol[:, 1] * dz
        dx = -(delx + GG.T @ dlam) / diagx
    else:  # unknowns (dx, dz): diag(diagx, zet/z) + [GG, -a]^T D_lam^-1 [GG, -a]
        dli = 1.0 / diaglamyi
        Ga = jnp.concatenate([GG, -el.a[:, None]], axis=1)
        K = jnp.diag(jnp.concatenate([diagx, jnp.atleast_1d(zet / z)])) + (Ga.T * dli) @ Ga
        rhs = jnp.concatenate(
            [-delx - GG.T @ (dellamyi * dli), jnp.atleast_1d(-delz + el.a @ (dellamyi * dli))]
        )
        sol = _spd_solve(K, rhs[:, None])[:, 0]
        dx, dz = sol[:n], sol[n]
        dlam = (GG @ dx - el.a * dz + dellamyi) * dli
    dy = (dlam - dely) / diagy
    dxsi = -xsi + epsi / xa - xsi * dx / xa
    deta = -eta + epsi / bx + eta * dx / bx
    dmu = -mu + epsi / y - mu * dy / y
    dzet = -zet + epsi / z - zet * dz / z
    ds = -s + epsi / lam - s * dlam / lam
    return (dx, dy, dz, dlam, dxsi, deta, dmu, dzet, ds)


def _max_step(ap, w, dw):
    """Largest step in (0, 1] that keeps every positive variable at least 1% inside its bound."""
    x = w[0]
    dx = dw[0]
    ratios = [jnp.max(-1.01 * dx / (x - ap.alpha)), jnp.max(1.01 * dx / (ap.beta - x))]
    for v, dv in zip(w[1:], dw[1:]):
        ratios.append(jnp.max(-1.01 * dv / v))
    return 1.0 / jnp.maximum(jnp.max(jnp.stack(ratios)), 1.0)


def solve_subproblem(ap: Approximation, el: Elastic, epsimin=1e-11, max_newton=300, max_halvings=50):
    """Primal-dual interior-point solution of the MMA subproblem (Svanberg's ``subsolv`` scheme).

    Starts from x = (alpha + beta)/2, y = z = lam = s = zet = 1, xsi = max(1/(x - alpha), 1),
    eta = max(1/(beta - x), 1), mu = max(1, c/2) and eps = 1; stops when eps < epsimin or after
    ``max_newton`` Newton steps in all.  Returns a ``SubSolution``.
    """
    m, n = ap.P.shape
    dtype = ap.p0.dtype
    x = 0.5 * (ap.alpha + ap.beta)
    one_m = jnp.ones(m, dtype)
    w0 = (
        x,
        one_m,
        jnp.ones((), dtype),
        one_m,
        jnp.maximum(1.0 / (x - ap.alpha), 1.0),
        jnp.maximum(1.0 / (ap.beta - x), 1.0),
        jnp.maximum(one_m, 0.5 * el.c),
        jnp.ones((), dtype),
        one_m,
    )

    def cond(state):
        _, _, epsi, it = state
        return (epsi >= epsimin) & (it < max_newton)

    def body(state):
        w, r, epsi, it = state
        norm0 = jnp.linalg.norm(_perturbed(r, epsi, n, m))
        dw = _newton_direction(ap, el, w, epsi)
        t0 = _max_step(ap, w, dw)

        def ls_cond(ls):
            _, _, _, norm_new, k = ls
            return (norm_new > norm0) & (k < max_halvings)

        def ls_body(ls):
            t, _, _, _, k = ls
            t = 0.5 * t
            wn = jax.tree.map(lambda v, dv: v + t * dv, w, dw)
            rn = _residual(ap, el, wn)
            return t, wn, rn, jnp.linalg.norm(_perturbed(rn, epsi, n, m)), k + 1

        ls0 = (2.0 * t0, w, r, jnp.asarray(jnp.inf, dtype), 0)
        _, w, r, _, _ = jax.lax.while_loop(ls_cond, ls_body, ls0)
        # Next barrier level once the residual at this one is below 0.9 eps (Svanberg's rule).
        done = jnp.max(jnp.abs(_perturbed(r, epsi, n, m))) < 0.9 * epsi
        return w, r, jnp.where(done, 0.1 * epsi, epsi), it + 1

    state0 = (w0, _residual(ap, el, w0), jnp.ones((), dtype), 0)
    w, r, epsi, it = jax.lax.while_loop(cond, body, state0)
    res = jnp.max(jnp.abs(_perturbed(r, 10.0 * epsi, n, m)))
    return SubSolution(*w, iterations=it, residual=res)
