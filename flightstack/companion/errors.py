"""The companion's exceptions: each message names what is wrong (file, field, value, vehicle)."""

from __future__ import annotations


class CompanionError(Exception):
    """Base of every error the companion reports to its user."""


class ConfigError(CompanionError, ValueError):
    """A configuration file, option or trajectory parameter that cannot be flown."""


class LinkError(CompanionError):
    """The vehicle could not be reached, or stopped answering."""


class CommandFailed(CompanionError):
    """The vehicle refused a command or never acknowledged it."""


class VehicleUnhealthy(CompanionError):
    """A pre-engage health check failed: the companion refuses to take control."""
