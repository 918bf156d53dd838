"""Departures from the model's range of validity, reported with a result (DESIGN.md section 5, `warnings`):
the small-strain local element (axial and shear strains), the section polar (cl) and Prandtl-Glauert (Mach).
The solve still runs; these say where its answer stops meaning what the model assumes."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from morphjax.aero.weissinger import MACH_WARN
from morphjax.structure.assembly import section_loads

__all__ = ["CL_LIMIT", "STRAIN_LIMIT", "mach_warning", "model_warnings", "section_strains"]

STRAIN_LIMIT = 0.03  # axial or shear strain of the linear local element (paper eq. 1: small strains)
CL_LIMIT = 1.0  # |section cl| of the attached-flow polar cd = C1 + C2 cl^2 ([aero] viscous; paper eq. 13)


@partial(jax.jit, static_argnames="topology")
def section_strains(topology, beam, state):
    """Axial and shear strains (n_el, 2 ends, 3) of every element at both end sections, in the section frame:
    s = C^-1 m, m the section's internal load (`assembly.section_loads`)."""
    loads = section_loads(topology, beam, state)
    return jnp.linalg.solve(beam.C, loads[..., None])[..., :3, 0]


def mach_warning(mach):
    """The warning (a string) for a free-stream Mach number above MACH_WARN, else None."""
    if mach > MACH_WARN:
        return (f"flight.mach = {mach:.3f} > {MACH_WARN}: Prandtl-Glauert loses accuracy (no transonic "
                "effects)")
    return None


def model_warnings(strains, panel_cl=None, mach=None):
    """Departures from the model's validity at a state, as messages: element strains (`section_strains`)
    above STRAIN_LIMIT, section |cl| above CL_LIMIT, Mach above MACH_WARN. Host side (returns Python strings)."""
    out = []
    strains = np.abs(np.asarray(strains))
    for j, name in enumerate(("axial", "shear (chordwise)", "shear (normal)")):
        worst = strains[:, :, j].max(axis=1)
        bad = np.flatnonzero(worst > STRAIN_LIMIT)
        if bad.size:
            k = bad[np.argmax(worst[bad])]
            out.append(f"{name} strain up to {worst[k]:.3g} (element {k}; {bad.size} element(s) above "
                       f"{STRAIN_LIMIT:g}): beyond the small-strain element (paper eq. 1)")
    if panel_cl is not None:
        cl = np.abs(np.asarray(panel_cl))
        bad = np.flatnonzero(cl > CL_LIMIT)
        if bad.size:
            k = bad[np.argmax(cl[bad])]
            out.append(f"section |cl| up to {cl[k]:.3g} (panel {k}; {bad.size} panel(s) above {CL_LIMIT:g}): "
                       f"beyond the attached-flow range |cl| <= {CL_LIMIT:g} of the polar cd = C1 + C2 cl^2 "
                       "(no stall)")
    if mach is not None and mach_warning(mach):
        out.append(mach_warning(mach))
    return out
