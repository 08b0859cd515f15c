"""Seeded lattice noise: pure functions of ground coordinates, compiled with numba.

Value noise with a smoothstep fade and fractal sums (fBm) in the manner of Perlin's
"Improving noise" (SIGGRAPH 2002) and Ebert et al., *Texturing and Modeling*, ch. 2. The
lattice hash is the SplitMix64 finaliser (Steele, Lea, Flood, OOPSLA 2014), so a value
depends only on the integer lattice point and the seed: overlapping frames agree.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_MIX_A = uint64(0xBF58476D1CE4E5B9)
_MIX_B = uint64(0x94D049BB133111EB)
_PRIME_Y = uint64(0xC2B2AE3D27D4EB4F)
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def hash_u64(ix: int, iy: int, seed: int) -> np.uint64:
    """SplitMix64 of the lattice point ``(ix, iy)`` under ``seed``."""
    z = uint64(ix) * _GOLDEN ^ uint64(iy) * _PRIME_Y ^ uint64(seed) * _MIX_B
    z = (z ^ (z >> uint64(30))) * _MIX_A
    z = (z ^ (z >> uint64(27))) * _MIX_B
    return z ^ (z >> uint64(31))


@njit(cache=True, inline="always")
def hash01(ix: int, iy: int, seed: int) -> float:
    """A uniform number in [0, 1) for the lattice point ``(ix, iy)``."""
    return float(hash_u64(ix, iy, seed) >> uint64(11)) * _INV_2_53


@njit(cache=True, inline="always")
def value_noise(x: float, y: float, seed: int) -> float:
    """Smooth value noise in [0, 1) at ``(x, y)`` in lattice units."""
    fx0 = math.floor(x)
    fy0 = math.floor(y)
    ix = int(fx0)
    iy = int(fy0)
    tx = x - fx0
    ty = y - fy0
    sx = tx * tx * (3.0 - 2.0 * tx)
    sy = ty * ty * (3.0 - 2.0 * ty)
    v00 = hash01(ix, iy, seed)
    v10 = hash01(ix + 1, iy, seed)
    v01 = hash01(ix, iy + 1, seed)
    v11 = hash01(ix + 1, iy + 1, seed)
    a = v00 + sx * (v10 - v00)
    b = v01 + sx * (v11 - v01)
    return a + sy * (b - a)


@njit(cache=True)
def fbm(x: float, y: float, seed: int, octaves: int) -> float:
    """Fractal sum of ``octaves`` value noises (lacunarity 2, gain 0.5), in [0, 1)."""
    total = 0.0
    amp = 1.0
    norm = 0.0
    freq = 1.0
    for k in range(octaves):
        # Each octave gets its own seed and an irrational offset, so lattices never align.
        total += amp * value_noise(x * freq + 0.31 * k, y * freq - 0.17 * k, seed + 1013 * k)
        norm += amp
        amp *= 0.5
        freq *= 2.0
    return total / norm


@njit(cache=True)
def fbm_points(
    n_m: np.ndarray, e_m: np.ndarray, scale_m: float, seed: int, octaves: int
) -> np.ndarray:
    """``fbm`` at ground points (metres), with lattice spacing ``scale_m``."""
    out = np.empty(n_m.shape[0])
    for i in range(n_m.shape[0]):
        out[i] = fbm(n_m[i] / scale_m, e_m[i] / scale_m, seed, octaves)
    return out
