"""The world package's exceptions: catch ``WorldError`` to catch them all."""

from __future__ import annotations

from sitl.errors import InvalidInput, SimulationError


class WorldError(InvalidInput):
    """A world, patch, pose or tile request that cannot be honoured; the message says why."""


class RenderError(WorldError):
    """A frame that cannot be rendered (camera sees the horizon, ground too far, ...)."""


class CaptureError(SimulationError, ValueError):
    """A capture record or frames directory that cannot be read or written."""
