"""International Standard Atmosphere (ISO 2533), geopotential altitude 0-32 km, in JAX (jittable, vmappable).

Layers: troposphere (lapse -6.5 K/km to 11 km), isothermal tropopause (216.65 K to 20 km), stratosphere
(+1 K/km to 32 km). p = p_b (T / T_b)^(-g / (R L)) in a layer of lapse L, p = p_b exp(-g (h - h_b) / (R T_b))
where L = 0; rho = p / (R T); speed of sound a = sqrt(gamma R T).
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Atmosphere", "G0", "GAMMA", "MAX_ALTITUDE", "R_AIR", "isa"]

G0 = 9.80665  # m/s^2
R_AIR = 287.05287  # J/(kg K)
GAMMA = 1.4
T_SL, P_SL = 288.15, 101325.0
_H = (0.0, 11000.0, 20000.0)  # layer bases (m)
_LAPSE = (-0.0065, 0.0, 0.001)  # K/m
MAX_ALTITUDE = 32000.0


class Atmosphere(NamedTuple):
    temperature: jnp.ndarray  # K
    pressure: jnp.ndarray  # Pa
    density: jnp.ndarray  # kg/m^3
    speed_of_sound: jnp.ndarray  # m/s


@functools.cache
def _layer_bases():
    """(h_b, T_b, p_b, lapse) of each layer; computed on first use (not on import: that would start JAX's
    backend, too early for jax.distributed), eagerly even inside a trace."""
    T, p, bases = T_SL, P_SL, []
    for i, (h, lapse) in enumerate(zip(_H, _LAPSE)):
        bases.append((h, T, p, lapse))
        if i + 1 < len(_H):
            dh = _H[i + 1] - h
            T_top = T + lapse * dh
            if lapse:
                p = p * (T_top / T) ** (-G0 / (R_AIR * lapse))
            else:
                with jax.ensure_compile_time_eval():
                    p = p * jnp.exp(-G0 * dh / (R_AIR * T)).item()
            T = T_top
    return bases


def isa(altitude):
    """ISA state at geopotential altitude (m), 0 <= altitude <= 32 km (host code checks the range)."""
    h = jnp.asarray(altitude, dtype=float)
    T = jnp.zeros_like(h)
    p = jnp.zeros_like(h)
    for h_b, T_b, p_b, lapse in _layer_bases():  # each layer overwrites the ones below it
        hl = jnp.maximum(h, h_b)  # keeps the unused branches finite (and their gradients)
        Tl = T_b + lapse * (hl - h_b)
        if lapse:
            pl = p_b * (Tl / T_b) ** (-G0 / (R_AIR * lapse))
        else:
            pl = p_b * jnp.exp(-G0 * (hl - h_b) / (R_AIR * T_b))
        T = jnp.where(h >= h_b, Tl, T)
        p = jnp.where(h >= h_b, pl, p)
    return Atmosphere(T, p, p / (R_AIR * T), jnp.sqrt(GAMMA * R_AIR * T))
