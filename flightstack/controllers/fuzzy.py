"""The Mamdani fuzzy system of thesis §4.3 / Table 4.1, vectorised over channels.

The system (thesis §4.3.1): two inputs, the sliding surface S and its derivative Ṡ, both
normalised to the universe [-1.5, 1.5]; one output on the same universe; seven Gaussian
sets NB, NM, NS, Z, PS, PM, PB on each variable, σ = 0.2123, centres evenly spaced on
[-1.5, 1.5] (0.5 apart); min for AND and implication, max for aggregation, centroid
defuzzification. The centroid is taken over a fixed output grid (``OUTPUT_POINTS`` points
spanning the universe), as the centroid of the piecewise-linear aggregated set, exactly as
scikit-fuzzy's ``defuzz(..., "centroid")`` computes it.

Table 4.1 is read with rows indexed by S and columns by Ṡ (its corner cell is "SS'": S down,
S' across), and is kept exactly as printed (``RULES``).

How the controller reads the output (the reading of Table 4.1 implemented here)
-------------------------------------------------------------------------------
The table outputs NB..PB, negative values included, while the stability proof (4.38–4.58)
needs a switching gain k > 0. The table is therefore not read as the gain itself but as the
*shape* of the switching term: its output is large and positive for S, Ṡ negative, large and
negative for S, Ṡ positive, i.e. it behaves like -sign(S + Ṡ) with a smooth transition, a
fuzzy boundary layer that also brakes the approach (row NB, column PB is Z: S is already
returning fast). The sliding-mode law uses

    ψ(S, Ṡ) = -(f(Sₙ, Ṡₙ) - f(-Sₙ, -Ṡₙ)) / (2 f_max)   in [-1, 1],

in place of sign(S) (``FuzzySystem.switching``), and an adaptive law sets the magnitude
k > 0 (see ``sliding_mode.FuzzyAdaptiveGain``). Two remarks on that formula:

- the minus sign turns the table's "output opposes S" convention (control written as
  u = -k·out with S = x - x_d) into the thesis's 4.10–4.12 convention (S = a e + ė with
  e = x_d - x, U = ... + k sign(S)), so ψ has the sign of S where the proof needs it;
- the printed table is not odd-symmetric: four cell pairs break f(-S, -Ṡ) = -f(S, Ṡ),
  namely (NB, PS)=PS vs (PB, NS)=NM, (NM, NM)=PB vs (PM, PM)=NM, (NM, Z)=PS vs (PM, Z)=NM and
  (NS, NS)=PM vs (PS, PS)=NS. Evaluated as printed, f(0, 0) = 0.054 (4 % of full scale): a
  switching term that does not vanish on the surface, i.e. a constant push the loop would
  have to fight. Rather than guess which cell is the typo, the controller uses the odd part
  of the printed surface, which keeps every rule's intent, vanishes at (0, 0), and has the
  sign of S wherever S·Ṡ >= 0 (where the reaching condition S·Ṡ < 0 must be enforced).

``FuzzySystem.evaluate`` is the raw Mamdani output, as printed, for checking against other
implementations. Cost on a 2-core x86-64 CPU: a 6-channel ``evaluate`` ≈ 5 µs, a 6-channel
``switching`` (12 Mamdani evaluations sharing memberships) ≈ 12 µs: one compiled loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

LABELS = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")
UNIVERSE = (-1.5, 1.5)
SIGMA = 0.2123
OUTPUT_POINTS = 121
"""Output grid points: 0.025 apart, i.e. ~8.5 points per σ, enough for a smooth centroid."""

# Table 4.1 as printed: rows S = NB..PB, columns Ṡ = NB..PB.
RULES: tuple[tuple[str, ...], ...] = (
    ("PB", "PB", "PM", "PM", "PS", "Z", "Z"),
    ("PB", "PB", "PM", "PS", "PS", "Z", "NS"),
    ("PM", "PM", "PM", "PS", "Z", "NS", "NS"),
    ("PM", "PM", "PS", "Z", "NS", "NM", "NM"),
    ("PS", "PS", "Z", "NS", "NS", "NM", "NM"),
    ("PS", "Z", "NS", "NM", "NM", "NM", "NB"),
    ("Z", "Z", "NM", "NM", "NM", "NB", "NB"),
)


def centres() -> np.ndarray:
    """The seven set centres, evenly spaced on the universe."""
    return np.linspace(UNIVERSE[0], UNIVERSE[1], len(LABELS))


class FuzzySystem:
    """Mamdani inference of Table 4.1 on arrays of normalised (S, Ṡ) pairs."""

    def __init__(
        self,
        rules: tuple[tuple[str, ...], ...] = RULES,
        sigma: float = SIGMA,
        output_points: int = OUTPUT_POINTS,
    ) -> None:
        n = len(LABELS)
        if len(rules) != n or any(len(row) != n for row in rules):
            raise ValueError(f"rules must be a {n}x{n} table")
        if not (np.isfinite(sigma) and sigma > 0):
            raise ValueError(f"sigma must be finite and > 0, got {sigma!r}")
        if output_points < 3:
            raise ValueError(f"output_points must be >= 3, got {output_points!r}")
        self.centres = centres()
        self.sigma = float(sigma)
        self._inv_two_var = 1.0 / (2.0 * self.sigma**2)
        self.grid = np.linspace(UNIVERSE[0], UNIVERSE[1], output_points)
        self._w_num, self._w_den = centroid_weights(self.grid)
        # Output membership functions on the grid, (7, G): fixed, so computed once.
        self._out_mf = np.exp(
            -((self.grid[None, :] - self.centres[:, None]) ** 2) * self._inv_two_var
        )
        # Output label of each rule cell, row-major over (S, Ṡ).
        self._cell_label = np.array(
            [[LABELS.index(cell) for cell in row] for row in rules], dtype=np.int64
        ).ravel()
        # Full scale of the odd part, reached at the corners (S, Ṡ both NB or both PB).
        self.f_max = float(self.odd_part(np.array([UNIVERSE[0]]), np.array([UNIVERSE[0]]))[0])

    def _work(self) -> np.ndarray:
        """Working space for one ``_mamdani`` call (fresh: the system may be shared)."""
        return np.empty(work_size(self.centres.shape[0], self._w_num.shape[0]))

    def memberships(self, x: np.ndarray) -> np.ndarray:
        """Degrees of membership of each value in NB..PB, shape (..., 7)."""
        return np.exp(-((x[..., None] - self.centres) ** 2) * self._inv_two_var)

    def evaluate(self, s_norm: np.ndarray, sdot_norm: np.ndarray) -> np.ndarray:
        """Crisp Table 4.1 output for 1-D arrays of normalised S and Ṡ (clipped to the universe)."""
        return self._infer(s_norm, sdot_norm, odd=False)

    def odd_part(self, s_norm: np.ndarray, sdot_norm: np.ndarray) -> np.ndarray:
        """(f(s, ṡ) - f(-s, -ṡ)) / 2 for 1-D arrays of normalised S and Ṡ."""
        return self._infer(s_norm, sdot_norm, odd=True)

    def _infer(self, s_norm: np.ndarray, sdot_norm: np.ndarray, odd: bool) -> np.ndarray:
        s = np.asarray(s_norm, dtype=float).ravel()
        sd = np.asarray(sdot_norm, dtype=float).ravel()
        if s.shape != sd.shape:
            raise ValueError(f"S and Ṡ must have the same length, got {s.shape} and {sd.shape}")
        out = np.empty(s.shape[0])
        _mamdani(
            s, sd, self.centres, self._inv_two_var, self._cell_label, self._out_mf,
            UNIVERSE[0], UNIVERSE[1], self._w_num, self._w_den, odd, out, self._work(),
        )  # fmt: skip
        return out

    def switching(self, s_norm: np.ndarray, sdot_norm: np.ndarray) -> np.ndarray:
        """ψ in [-1, 1]: the odd part of the table, in the sign convention of sign(S).

        See the module docstring: ψ(0, 0) = 0, ψ(-s, -ṡ) = -ψ(s, ṡ), ψ → 1 for S, Ṡ ≫ 0.
        """
        s = np.ascontiguousarray(s_norm, dtype=float)
        sd = np.ascontiguousarray(sdot_norm, dtype=float)
        if s.ndim != 1 or s.shape != sd.shape:
            raise ValueError(f"S and Ṡ must be 1-D of one length, got {s.shape} and {sd.shape}")
        out = np.empty(s.shape[0])
        _mamdani(
            s, sd, self.centres, self._inv_two_var, self._cell_label, self._out_mf,
            UNIVERSE[0], UNIVERSE[1], self._w_num, self._w_den, True, out, self._work(),
        )  # fmt: skip
        return np.clip(out * (-1.0 / self.f_max), -1.0, 1.0)


def work_size(sets: int, grid_points: int) -> int:
    """The length of ``_mamdani``'s working space for ``sets`` input sets and an output grid
    of ``grid_points``."""
    return 4 * sets + grid_points


def centroid_weights(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weights w_num, w_den with centroid = (w_num·μ) / (w_den·μ) for μ sampled on ``grid``.

    The centroid is that of the piecewise-linear interpolant of μ (as scikit-fuzzy's
    ``defuzz(..., "centroid")`` computes it), which is linear in the samples: segment
    [x₁, x₂] of width h has area h (μ₁ + μ₂) / 2 and moment h (μ₁(2x₁ + x₂) + μ₂(x₁ + 2x₂)) / 6.
    """
    h = np.diff(grid)
    w_den = np.zeros_like(grid)
    w_num = np.zeros_like(grid)
    w_den[:-1] += h / 2.0
    w_den[1:] += h / 2.0
    w_num[:-1] += h * (2.0 * grid[:-1] + grid[1:]) / 6.0
    w_num[1:] += h * (grid[:-1] + 2.0 * grid[1:]) / 6.0
    return w_num, w_den


@njit(cache=True)
def _centroid(level, out_mf, w_num, w_den, agg):
    """Centroid of the aggregated set max_k min(level[k], μ_k(y)) on the output grid,
    aggregated in ``agg`` (G; scratch, overwritten).

    The aggregation runs label by label over the whole grid (a loop the compiler
    vectorises); max and min are exact, so the order changes no bit of the result."""
    grid_n = w_num.shape[0]
    agg[:] = 0.0
    for k in range(level.shape[0]):
        lk = level[k]
        mf = out_mf[k]
        for g in range(grid_n):
            v = min(lk, mf[g])
            agg[g] = v if v > agg[g] else agg[g]
    num = 0.0
    den = 0.0
    for g in range(grid_n):
        num += agg[g] * w_num[g]
        den += agg[g] * w_den[g]
    return num / den


@njit(cache=True)
def _mamdani(s, sd, centres, inv_two_var, cell_label, out_mf, lo, hi, w_num, w_den, odd, out,
             work):  # fmt: skip
    """Min-AND, min-implication, max-aggregation, centroid, for each pair (s[b], sd[b]).

    With ``odd`` it returns (f(s, ṡ) - f(-s, -ṡ)) / 2 instead, sharing the memberships: the
    sets are symmetric, so the reflected input fires cell (i, j) with the strength that the
    direct input gives cell (n-1-i, n-1-j). A compiled loop: NumPy broadcasting spends
    ~15 µs on the (batch, 7, grid) aggregation alone for six channels. ``work`` (4 n + G)
    is its working space, so that the call allocates nothing (``work_size``).
    """
    n = centres.shape[0]
    mu_s, mu_sd = work[0:n], work[n : 2 * n]
    level, level_reflected = work[2 * n : 3 * n], work[3 * n : 4 * n]
    agg = work[4 * n : 4 * n + w_num.shape[0]]  # the centroids' scratch
    for b in range(s.shape[0]):
        sb = min(max(s[b], lo), hi)
        sdb = min(max(sd[b], lo), hi)
        for i in range(n):
            mu_s[i] = math.exp(-((sb - centres[i]) ** 2) * inv_two_var)
            mu_sd[i] = math.exp(-((sdb - centres[i]) ** 2) * inv_two_var)
            level[i] = 0.0
            level_reflected[i] = 0.0
        for i in range(n):
            for j in range(n):
                w = min(mu_s[i], mu_sd[j])
                k = int(cell_label[i * n + j])  # int64 labels, or float ones (kernels' table)
                if w > level[k]:
                    level[k] = w
                if odd:
                    k = int(cell_label[(n - 1 - i) * n + (n - 1 - j)])
                    if w > level_reflected[k]:
                        level_reflected[k] = w
        out[b] = _centroid(level, out_mf, w_num, w_den, agg)
        if odd:
            out[b] = 0.5 * (out[b] - _centroid(level_reflected, out_mf, w_num, w_den, agg))
