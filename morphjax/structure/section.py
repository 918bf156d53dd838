"""Cross-section stiffness: the 6x6 constitutive matrix C of the Timoshenko beam.

Order of strains and stress resultants (DESIGN.md section 3): axial, shear along the chord (e2), shear normal
to the wing (e3), torsion, flap bending (about e2), edge bending (about e3); section frame e1 along the beam,
e3 the `up` direction made orthogonal to e1, e2 = e3 x e1.
"""

import numpy as np
import jax.numpy as jnp

__all__ = ["NAMES", "check_spd", "diagonal_stiffness"]

NAMES = ("EA", "GA_chord", "GA_normal", "GJ", "EI_flap", "EI_edge")


def diagonal_stiffness(EA, GA_chord, GA_normal, GJ, EI_flap, EI_edge):
    """C = diag(EA, GA_chord, GA_normal, GJ, EI_flap, EI_edge); units N, N, N, N m^2, N m^2, N m^2."""
    return jnp.diag(jnp.stack([jnp.asarray(v, dtype=float) for v in (EA, GA_chord, GA_normal, GJ, EI_flap, EI_edge)]))


def check_spd(C, name="C"):
    """Refuse a section stiffness that is not finite, symmetric and positive definite (host side)."""
    C = np.asarray(C, dtype=float)
    if C.shape != (6, 6):
        raise ValueError(f"{name}: section stiffness must be 6x6, got shape {C.shape}")
    if not np.all(np.isfinite(C)):
        raise ValueError(f"{name}: section stiffness has non-finite entries")
    if not np.allclose(C, C.T, rtol=1e-10, atol=1e-12 * np.abs(C).max()):
        raise ValueError(f"{name}: section stiffness is not symmetric")
    if np.linalg.eigvalsh(C).min() <= 0.0:
        raise ValueError(f"{name}: section stiffness is not positive definite")
    return C
