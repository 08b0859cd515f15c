"""Anti-aliased drawing of capsules (stadium shapes) into uint8 RGB images, with numba.

Every drawn thing in the world (insects, pebbles, rocks, twigs, their shadows) is a capsule:
a segment ``(x0, y0)–(x1, y1)`` swept by a disc of radius ``r`` (pixels). Coverage is the
signed distance to that shape clipped to one pixel ("1-pixel box filter", as in Gupta and
Sproull's anti-aliased lines, SIGGRAPH 1981). Pixel centres sit at integer coordinates, the
OpenCV convention the camera model uses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def draw_capsules(
    img: np.ndarray,
    x0: np.ndarray,
    y0: np.ndarray,
    x1: np.ndarray,
    y1: np.ndarray,
    radius: np.ndarray,
    color_a: np.ndarray,
    color_b: np.ndarray,
    stripes: np.ndarray,
    alpha: np.ndarray,
    shade: np.ndarray,
    sun_x: float,
    sun_y: float,
) -> None:
    """Paint capsules over ``img`` (H, W, 3) uint8, in order.

    ``stripes[k] > 0`` alternates ``color_a`` and ``color_b`` that many half-periods along
    the body (a banded hopper); ``shade[k]`` brightens the side facing the sun direction
    ``(sun_x, sun_y)`` (unit vector in image axes) and darkens the other.
    """
    h = img.shape[0]
    w = img.shape[1]
    for k in range(x0.shape[0]):
        r = radius[k]
        ax = x0[k]
        ay = y0[k]
        dx = x1[k] - ax
        dy = y1[k] - ay
        l2 = dx * dx + dy * dy
        cx = ax + 0.5 * dx
        cy = ay + 0.5 * dy
        extent = r + 0.5 * math.sqrt(l2) + 1e-6
        xmin = max(int(math.floor(min(ax, ax + dx) - r - 1.0)), 0)
        xmax = min(int(math.ceil(max(ax, ax + dx) + r + 1.0)), w - 1)
        ymin = max(int(math.floor(min(ay, ay + dy) - r - 1.0)), 0)
        ymax = min(int(math.ceil(max(ay, ay + dy) + r + 1.0)), h - 1)
        a_k = alpha[k]
        for py in range(ymin, ymax + 1):
            for px in range(xmin, xmax + 1):
                if l2 > 1e-12:
                    t = ((px - ax) * dx + (py - ay) * dy) / l2
                    t = min(max(t, 0.0), 1.0)
                else:
                    t = 0.5
                qx = px - (ax + t * dx)
                qy = py - (ay + t * dy)
                d = math.sqrt(qx * qx + qy * qy)
                cov = r + 0.5 - d
                if cov <= 0.0:
                    continue
                if cov > 1.0:
                    cov = 1.0
                a = cov * a_k
                use_b = stripes[k] > 0.0 and math.sin(t * stripes[k] * math.pi) < 0.0
                f = 1.0 + shade[k] * ((px - cx) * sun_x + (py - cy) * sun_y) / extent
                for c in range(3):
                    col = color_b[k, c] if use_b else color_a[k, c]
                    v = img[py, px, c] * (1.0 - a) + min(col * f, 255.0) * a
                    img[py, px, c] = np.uint8(min(max(v + 0.5, 0.0), 255.0))


@njit(cache=True, nogil=True)
def darken_capsules(
    img: np.ndarray,
    x0: np.ndarray,
    y0: np.ndarray,
    x1: np.ndarray,
    y1: np.ndarray,
    radius: np.ndarray,
    strength: np.ndarray,
) -> None:
    """Multiply ``img`` by ``1 - strength·coverage`` under each capsule (cast shadows)."""
    h = img.shape[0]
    w = img.shape[1]
    for k in range(x0.shape[0]):
        r = radius[k]
        ax = x0[k]
        ay = y0[k]
        dx = x1[k] - ax
        dy = y1[k] - ay
        l2 = dx * dx + dy * dy
        xmin = max(int(math.floor(min(ax, ax + dx) - r - 1.0)), 0)
        xmax = min(int(math.ceil(max(ax, ax + dx) + r + 1.0)), w - 1)
        ymin = max(int(math.floor(min(ay, ay + dy) - r - 1.0)), 0)
        ymax = min(int(math.ceil(max(ay, ay + dy) + r + 1.0)), h - 1)
        for py in range(ymin, ymax + 1):
            for px in range(xmin, xmax + 1):
                if l2 > 1e-12:
                    t = ((px - ax) * dx + (py - ay) * dy) / l2
                    t = min(max(t, 0.0), 1.0)
                else:
                    t = 0.5
                qx = px - (ax + t * dx)
                qy = py - (ay + t * dy)
                cov = r + 0.5 - math.sqrt(qx * qx + qy * qy)
                if cov <= 0.0:
                    continue
                f = 1.0 - strength[k] * min(cov, 1.0)
                for c in range(3):
                    img[py, px, c] = np.uint8(img[py, px, c] * f + 0.5)


class Capsules:
    """A batch of capsules in ground metres (N, E): bodies to paint or shadows to cast.

    Arrays have one row per capsule; ``color_a``/``color_b`` are (n, 3) RGB in 0–255.
    """

    __slots__ = (
        "alpha",
        "color_a",
        "color_b",
        "e0",
        "e1",
        "n0",
        "n1",
        "radius_m",
        "shade",
        "stripes",
    )

    def __init__(
        self,
        n0: np.ndarray,
        e0: np.ndarray,
        n1: np.ndarray,
        e1: np.ndarray,
        radius_m: np.ndarray,
        color_a: np.ndarray | None = None,
        color_b: np.ndarray | None = None,
        stripes: np.ndarray | None = None,
        alpha: np.ndarray | None = None,
        shade: np.ndarray | None = None,
    ) -> None:
        count = len(n0)
        self.n0 = np.asarray(n0, dtype=np.float64)
        self.e0 = np.asarray(e0, dtype=np.float64)
        self.n1 = np.asarray(n1, dtype=np.float64)
        self.e1 = np.asarray(e1, dtype=np.float64)
        self.radius_m = np.asarray(radius_m, dtype=np.float64)
        self.color_a = (
            np.zeros((count, 3)) if color_a is None else np.asarray(color_a, dtype=np.float64)
        )
        self.color_b = self.color_a if color_b is None else np.asarray(color_b, dtype=np.float64)
        self.stripes = np.zeros(count) if stripes is None else np.asarray(stripes, np.float64)
        self.alpha = np.ones(count) if alpha is None else np.asarray(alpha, dtype=np.float64)
        self.shade = np.zeros(count) if shade is None else np.asarray(shade, dtype=np.float64)

    def __len__(self) -> int:
        return len(self.n0)

    def take(self, index: np.ndarray) -> Capsules:
        """The capsules selected by ``index`` (mask or integer indices)."""
        return Capsules(
            self.n0[index],
            self.e0[index],
            self.n1[index],
            self.e1[index],
            self.radius_m[index],
            self.color_a[index],
            self.color_b[index],
            self.stripes[index],
            self.alpha[index],
            self.shade[index],
        )

    def bounds_mask(self, n_min: float, e_min: float, n_max: float, e_max: float) -> np.ndarray:
        """Which capsules may touch the box (their extent against its edges)."""
        r = self.radius_m
        return (
            (np.maximum(self.n0, self.n1) + r >= n_min)
            & (np.minimum(self.n0, self.n1) - r <= n_max)
            & (np.maximum(self.e0, self.e1) + r >= e_min)
            & (np.minimum(self.e0, self.e1) - r <= e_max)
        )

    @staticmethod
    def concat(parts: list[Capsules]) -> Capsules:
        """One batch holding ``parts`` in order."""
        if not parts:
            empty = np.zeros(0)
            return Capsules(empty, empty, empty, empty, empty)
        return Capsules(
            *(
                np.concatenate([getattr(p, name) for p in parts])
                for name in (
                    "n0",
                    "e0",
                    "n1",
                    "e1",
                    "radius_m",
                    "color_a",
                    "color_b",
                    "stripes",
                    "alpha",
                    "shade",
                )
            )
        )
