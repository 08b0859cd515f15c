"""The simulator's exception tree: catch ``SimulationError`` to catch them all."""


class SimulationError(Exception):
    """Base class of every error the simulator raises on purpose."""


class InvalidInput(SimulationError, ValueError):
    """A command, time step or other input to the plant is not acceptable."""


class SimulationDiverged(SimulationError, FloatingPointError):
    """The state became non-finite; the message says which component and from what."""
