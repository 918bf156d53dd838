"""`morphjax sweep`: a case over the grid of all combinations of varied inputs, one CSV row per point.

`--vary PATH=START:STOP:N` (N values from START to STOP, both included) or `--vary PATH=v1,v2,...`; PATH a
dotted case input as in `--sensitivities` (`flight.speed`, `twist.0.angle`, `segment.0.GJ`). The first
`--vary` varies slowest. Columns: the varied inputs, the outputs (dotted result paths), then `converged`,
`iterations`, `steps`, `load_level`, `residual_norm` and `message` (written by `morphjax.io.write_csv`).
"""

import itertools

import numpy as np

from morphjax.case import CaseError

__all__ = ["parse_vary", "grid", "run"]


def _number(text, spec):
    try:
        value = float(text)
    except ValueError:
        raise CaseError(f"--vary {spec}: {text!r} is not a number") from None
    if not np.isfinite(value):
        raise CaseError(f"--vary {spec}: {text!r} is not a finite number")
    return value


def parse_vary(spec):
    """(path, values) of one `--vary` argument."""
    path, sep, values = spec.partition("=")
    if not sep or not path or not values:
        raise CaseError(f"--vary {spec}: write PATH=START:STOP:N or PATH=v1,v2,...")
    if ":" in values:
        parts = values.split(":")
        if len(parts) != 3:
            raise CaseError(f"--vary {spec}: a range is START:STOP:N")
        start, stop = (_number(p, spec) for p in parts[:2])
        try:
            n = int(parts[2])
        except ValueError:
            raise CaseError(f"--vary {spec}: N = {parts[2]!r} is not a whole number") from None
        if n < 1:
            raise CaseError(f"--vary {spec}: an empty range (N = {n})")
        return path, np.linspace(start, stop, n)
    return path, np.array([_number(v, spec) for v in values.split(",")])


def grid(varies):
    """(paths, points (n, n_paths)) of all combinations, the first path varying slowest."""
    paths = [p for p, _ in varies]
    if len(set(paths)) != len(paths):
        raise CaseError(f"--vary: {next(p for p in paths if paths.count(p) > 1)} is varied twice")
    return paths, np.array(list(itertools.product(*(v for _, v in varies))), dtype=float).reshape(-1, len(paths))


def _message(converged, load_level, residual, singular):
    if converged:
        return "converged"
    why = "the tangent changed sign (divergence or a limit point)" if singular else "no convergence"
    return f"{why}: load level {load_level:.4g}, residual {residual:.3g}"


def run(source, varies, outputs, checkpoint=None, ordered=False, chunk_size=32, progress=True):
    """(header, rows) of the sweep of a case over the grid of `varies` [(path, values)] (`morphjax.sweep`:
    chunks of chunk_size points, each saved to `checkpoint` when done; ordered: warm-started along each
    chunk; with several processes, `morphjax.sweep.initialize` first, then every process calls run alike and
    gets all the rows): refused (CaseError) before anything is solved when a path or an output is not one of
    the case."""
    from morphjax.sensitivity import case_function
    from morphjax.sweep import sweep

    if not outputs:
        raise CaseError("--outputs: name at least one result path (e.g. aero.CD tip.displacement.2)")
    if chunk_size < 1:
        raise CaseError(f"--chunk {chunk_size}: at least one point per chunk")
    paths, points = grid(varies)
    f = case_function(source, paths, outputs, with_status=True)  # names a bad path or output
    y, status = sweep(f, points, chunk_size=chunk_size, checkpoint=checkpoint, ordered=ordered, progress=progress)
    header = [*paths, *outputs, "converged", "iterations", "steps", "load_level", "residual_norm", "message"]
    rows = []
    for k, x in enumerate(points):
        s = {name: np.asarray(getattr(status, name))[k] for name in
             ("converged", "iterations", "steps", "load_level", "residual_norm", "singular")}
        values = [repr(float(v)) for v in x] + [repr(float(v)) for v in np.asarray(y)[k]]
        rows.append(values + [str(bool(s["converged"])).lower(), int(s["iterations"]), int(s["steps"]),
                              repr(float(s["load_level"])), repr(float(s["residual_norm"])),
                              _message(bool(s["converged"]), float(s["load_level"]), float(s["residual_norm"]),
                                       bool(s["singular"]))])
    return header, rows
