"""Block-wise comparison of a Jacobian with a reference, each column of each block scaled by itself.

A comparison against a fraction of the largest entry is blind to every block far below it (EA = 1e9 puts
1e3 into 1e-6 of the largest entry, above whole aerodynamic, torsional and geometric blocks). Here every
block (rows x columns, e.g. moment rows x rotation columns) is compared column by column, each column
against its own largest reference entry in the block (with a floor of `floor` times the block's largest
entry, so that columns the reference has only at round-off level do not divide by zero).
"""

import numpy as np


def block_errors(J, ref, rows, cols, floor=1e-9):
    """{(row name, column name): max over the block's columns of max |J - ref| / scale}, for every pair of
    named index sets rows {name: indices} and cols {name: indices}; scale = the column's largest |ref| in
    the block, at least `floor` times the block's largest |ref|. Blocks that are zero in ref and J are 0."""
    J, ref = np.asarray(J), np.asarray(ref)
    out = {}
    for rn, ri in rows.items():
        for cn, ci in cols.items():
            a, b = J[np.ix_(ri, ci)], ref[np.ix_(ri, ci)]
            top = np.abs(b).max(initial=0.0)
            diff = np.abs(a - b).max(axis=0, initial=0.0)
            if top == 0.0:
                out[rn, cn] = float(diff.max(initial=0.0)) and np.inf
                continue
            scale = np.maximum(np.abs(b).max(axis=0), floor * top)
            out[rn, cn] = float((diff / scale).max())
    return out


def dof_sets(free_dofs, extra=None):
    """Named index sets of a reduced residual: 'translation' and 'rotation' among the free dofs (6 per node,
    in order), and the names of `extra` {name: positions after the free dofs}."""
    kind = np.asarray(free_dofs) % 6
    sets = {"translation": np.flatnonzero(kind < 3), "rotation": np.flatnonzero(kind >= 3)}
    n = len(kind)
    for name, positions in (extra or {}).items():
        sets[name] = n + np.asarray(positions)
    return sets
