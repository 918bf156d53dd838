"""Batched while loops as a lane queue: `jax.vmap` of a while loop runs until its slowest point is done, every
point computing meanwhile, so n points whose loops take different numbers of turns (a Newton solve: 1 to 3
continuation steps, 6 to 50 iterations) cost n times the longest. The queue iterates k = `lanes`(n) points
in lockstep and gives a finished point's lane to the next point: about the sum of the loops (divided among k
lanes), with the same result for every point; with one lane (a CPU's) it is a `jax.lax.map` of the unbatched
loop. Generic: it knows the loop only by its four functions."""

import jax
import jax.numpy as jnp

__all__ = ["lanes", "queue", "select"]


def lanes(n):
    """Points iterated at once when a loop runs under `jax.vmap` over n points (`queue`): all n on an
    accelerator, where a batched iteration costs little more than a single one; one on a CPU, where a batched
    iteration costs more per point than a single one (XLA:CPU runs batched LU factorisations and products
    point after point, with less efficient loops; measured on 2 cores, 32 flight points of the HALE wing,
    2026-12-24: 3.3 ms per point with 1 lane, the points one after the other, 3.5 with 4 lanes, 5.3 with
    32), so the queue solves the points one after the other inside the compiled program and the parallelism
    comes from sharding the batch across devices (`morphjax.sweep`)."""
    return n if jax.default_backend() != "cpu" else 1


def select(pred, a, b):
    """The tree `a` where pred, else `b` (leaf by leaf, jnp.where)."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), a, b)


def _point(i, tree, flags):
    """Point i of the batched leaves of `tree` (flags: a bool per leaf); the others are shared."""
    return jax.tree_util.tree_map(lambda a, b: a[i] if b else a, tree, flags)


def queue(init, step, running, outcome, n, init_args, init_batched, step_args, step_batched):
    """outcome(c) of the loop `c = init(*init_args); while running(c): c = step(c, *step_args)` for each of n
    points, as `jax.vmap` would give it: the leaves of init_args and step_args flagged in init_batched and
    step_batched (trees of bools like them) have the points on their leading axis, the others are shared.
    Returns the outcomes with the points on the leading axis."""
    k = lanes(n)
    if k == 1:  # one point after the other, each loop unbatched (a lax.cond in it stays a conditional)
        def one(i):
            step_i = _point(i, step_args, step_batched)
            return outcome(jax.lax.while_loop(running, lambda c: step(c, *step_i), init(*_point(i, init_args,
                                                                                              init_batched))))

        return jax.lax.map(one, jnp.arange(n))
    if k >= n:
        def whole(init_args, step_args):
            return outcome(jax.lax.while_loop(running, lambda c: step(c, *step_args), init(*init_args)))

        full = jax.tree_util.tree_map(lambda a, b: a if b else jnp.broadcast_to(a, (n,) + jnp.shape(a)),
                                      (init_args, step_args), (init_batched, step_batched))
        return jax.vmap(whole)(*full)

    begin = jax.vmap(lambda i: init(*_point(i, init_args, init_batched)))
    lane_step = jax.vmap(lambda c, i: step(c, *_point(i, step_args, step_batched)))
    lane_running = jax.vmap(running)
    select_lanes = jax.vmap(select)
    shapes = jax.eval_shape(lambda: jax.vmap(outcome)(begin(jnp.arange(n))))
    out = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)

    def body(q):
        c, point, active, next_point, out = q
        c = select_lanes(lane_running(c), lane_step(c, point), c)  # (per lane: rows of c, point)
        finished = active & ~lane_running(c)
        out = jax.tree_util.tree_map(lambda o, r: o.at[jnp.where(finished, point, n)].set(r, mode="drop"),
                                     out, jax.vmap(outcome)(c))
        new = next_point + jnp.cumsum(finished) - 1
        take = finished & (new < n)
        point = jnp.where(take, new, point)
        c = select_lanes(take, begin(point), c)
        return c, point, (active & ~finished) | take, next_point + jnp.sum(take), out

    point = jnp.arange(k)
    init_queue = (begin(point), point, jnp.ones(k, bool), jnp.array(k), out)
    return jax.lax.while_loop(lambda q: jnp.any(q[2]), body, init_queue)[-1]
