"""The attitude loop's torque allocated to rotor speeds in one compiled call.

The vehicle flies the sliding-mode attitude loop and the allocator back to back at 250 Hz:
as two compiled calls (``kernels.attitude_step``, ``allocation._allocate_wrench``) with a
``Wrench`` and the allocator's Python checks between them, the calls and their array
arguments cost more than the arithmetic. ``attitude_rotor_speeds`` runs the two kernels
in one call, the same operations in the same order (``SlidingModeAttitude.rotor_speeds``).
"""

from __future__ import annotations

from numba import njit

from flightstack.allocation import _allocate_wrench
from flightstack.controllers.kernels import attitude_step


@njit(cache=True)
def attitude_rotor_speeds(q, w, q_t, thrust, rate_ff, dt, primed, surf, table, torque,
                          allocation, speeds):  # type: ignore[no-untyped-def]  # fmt: skip
    """``attitude_step`` (its torque into ``torque``, ``surf`` committed) and, if it gave a
    finite torque, that wrench allocated on the allocator's buffer ``allocation`` into
    ``speeds``, and True; False with nothing changed otherwise."""
    if not attitude_step(q, w, q_t, thrust, rate_ff, dt, primed, surf, table, torque):
        return False
    _allocate_wrench(thrust, torque, allocation, speeds)
    return True
