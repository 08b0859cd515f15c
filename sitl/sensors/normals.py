"""Standard normal draws taken from a generator in blocks, handed out in the same order.

``numpy.random.Generator.standard_normal(n)`` yields the same numbers as n single draws in
a row, so a sensor that owns its generator outright may draw a block ahead and hand the
numbers out as asked: the values, and so a seeded run, stay identical, while one call per
few hundred samples replaces a call (about 1 µs) per sample. Only for a generator nobody
else draws from: sharing it would hand the other user numbers from further on.
"""

from __future__ import annotations

from typing import overload

import numpy as np

BLOCK = 1024


class NormalStream:
    """``standard_normal`` of ``rng``, drawn ``block`` numbers at a time."""

    def __init__(self, rng: np.random.Generator, block: int = BLOCK) -> None:
        self.rng = rng
        self._block = block
        self._buf = np.empty(0)
        self._i = 0

    @overload
    def standard_normal(self, size: None = None) -> float: ...
    @overload
    def standard_normal(self, size: int) -> np.ndarray: ...

    def standard_normal(self, size: int | None = None) -> float | np.ndarray:
        """The next ``size`` draws (a read-only view), or one float for ``size=None``."""
        n = 1 if size is None else size
        i = self._i
        if i + n > self._buf.shape[0]:
            left = self._buf[i:]
            self._buf = np.concatenate((left, self.rng.standard_normal(max(self._block, n))))
            self._buf.flags.writeable = False
            i = 0
        self._i = i + n
        if size is None:
            return float(self._buf[i])
        return self._buf[i : i + n]
