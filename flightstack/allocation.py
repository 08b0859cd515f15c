"""Motor allocation: collective thrust and body torques to rotor speeds, with PX4's
sequential desaturation.

The law is PX4's ``ControlAllocationSequentialDesaturation`` with ``MC_AIRMODE = 0`` (the
default, ``mixAirmodeDisabled``; PX4-Autopilot
``src/modules/control_allocator/ControlAllocation/ControlAllocationSequentialDesaturation.cpp``),
worked in rotor-thrust space: the actuator of rotor *i* is its normalised thrust
``u_i = ω_i² / ω_max²`` in ``[(ω_min/ω_max)², 1]``, which is linear in the wrench
(``[T, τ] = A ω²``, ``Airframe.allocation_matrix``). Like PX4
(``ControlAllocationPseudoInverse::normalizeControlAllocationMatrix``) the mix is normalised:
collective thrust 1 puts every rotor at full thrust, roll/pitch columns share one scale
(‖column‖² = n/2) and the largest yaw entry is 1, so PX4's desaturation thresholds mean the
same thing here.

Priorities, in order:

1. Mix thrust, roll and pitch. Desaturate along the thrust column, *reducing thrust only*
   (never raise thrust to unsaturate a motor: that would climb at idle).
2. Desaturate along the roll column, then along the pitch column (cut roll/pitch authority
   only for what shifting the collective could not fix).
3. Add yaw; desaturate along the yaw column against an upper limit raised by 15 % of the range
   (``MINIMUM_YAW_MARGIN``: keep some yaw at full thrust), then reduce thrust only to bring
   that margin back inside the real limit. Yaw is therefore cut first, before roll/pitch.
   One deviation: if that thrust reduction leaves a motor out of range (it pushes the low
   motors under their minimum when yaw is large near hover, and PX4's final clip then bends
   roll and pitch), the yaw step is redone against the true limits with no thrust traded, so
   an impossible yaw demand never costs thrust, roll or pitch that fitted without it.
4. Clip to the limits, compute the wrench actually delivered, and report per axis and sign
   whether the demand was not met (``Allocator.saturation``, as PX4's
   ``control_allocator_status.unallocated_torque`` feeds the rate controller's anti-windup).

Each desaturation step is PX4's: the gain ``k_min + k_max`` over the out-of-range motors
(ignoring motors whose column entry is below 0.2), applied once, then half of a second gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.airframe import Airframe

AXES = ("thrust", "roll", "pitch", "yaw")
MINIMUM_YAW_MARGIN = 0.15  # PX4: fraction of the range yaw may use above the upper limit
_WEAK_EFFECTIVENESS = 0.2  # PX4: do not desaturate with motors this weakly affected
_ACHIEVED_TOLERANCE = 1e-6  # PX4: torque_setpoint_achieved when |unallocated|² < 1e-6


@njit(cache=True)
def _desaturation_gain(vector, u, u_min, u_max):
    """PX4 ``computeDesaturationGain``: the shift along ``vector`` that best unsaturates ``u``."""
    k_min = 0.0
    k_max = 0.0
    for i in range(u.shape[0]):
        if abs(vector[i]) < _WEAK_EFFECTIVENESS:
            continue
        if u[i] < u_min:
            k = (u_min - u[i]) / vector[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if u[i] > u_max:
            k = (u_max - u[i]) / vector[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    # Motors over and under the limits may want opposite shifts: split the difference.
    return k_min + k_max


@njit(cache=True)
def _desaturate(u, vector, u_min, u_max, reduce_only):
    """PX4 ``desaturateActuators``: a full step then half a step along ``vector``.

    ``reduce_only`` stands for PX4's ``increase_only`` on the thrust axis: PX4's thrust column
    is negative (NED thrust), ours positive, so "only reduce thrust" is a gain <= 0 here.
    """
    gain = _desaturation_gain(vector, u, u_min, u_max)
    if reduce_only and gain > 0.0:
        return
    for i in range(u.shape[0]):
        u[i] += gain * vector[i]
    gain = 0.5 * _desaturation_gain(vector, u, u_min, u_max)
    for i in range(u.shape[0]):
        u[i] += gain * vector[i]


@njit(cache=True)
def _inside(u, u_min, u_max):
    for i in range(u.shape[0]):
        if not u_min - 1e-12 <= u[i] <= u_max + 1e-12:
            return False
    return True


@njit(cache=True)
def _allocate(control, mix, effectiveness, u_min, u_max, speed_max, unallocated, speeds,
              scratch):  # fmt: skip
    """Normalised ``control`` [T, roll, pitch, yaw] to rotor speeds into ``speeds``;
    ``unallocated`` out. ``scratch`` (3 n): the actuators' working space, so that the call
    allocates nothing (each array a kernel allocates costs it more than its arithmetic)."""
    n = mix.shape[0]
    u, without_yaw, with_yaw = scratch[:n], scratch[n : 2 * n], scratch[2 * n : 3 * n]
    for j in range(4):
        if not math.isfinite(control[j]):
            # A non-finite demand gives non-finite speeds: the caller's guard (Cascade) holds
            # its last good command, rather than the allocator inventing one.
            speeds[:] = np.nan
            unallocated[:] = 0.0
            return
    for i in range(n):
        u[i] = mix[i, 0] * control[0] + mix[i, 1] * control[1] + mix[i, 2] * control[2]
    _desaturate(u, mix[:, 0], u_min, u_max, True)
    _desaturate(u, mix[:, 1], u_min, u_max, False)
    _desaturate(u, mix[:, 2], u_min, u_max, False)
    # mixYaw: yaw may use a margin above the top, which lowering thrust then gives back.
    without_yaw[:] = u
    for i in range(n):
        u[i] += mix[i, 3] * control[3]
    with_yaw[:] = u
    _desaturate(u, mix[:, 3], u_min, u_max + (u_max - u_min) * MINIMUM_YAW_MARGIN, False)
    _desaturate(u, mix[:, 0], u_min, u_max, True)
    if not _inside(u, u_min, u_max) and _inside(without_yaw, u_min, u_max):
        # Deviation from PX4: where trading thrust for yaw pushed a motor out of range, PX4's
        # final clip would bend roll/pitch (and thrust); cut yaw against the true limits
        # instead, so thrust, roll and pitch stay exactly as they were without yaw.
        u[:] = with_yaw
        _desaturate(u, mix[:, 3], u_min, u_max, False)
    for i in range(n):
        u[i] = min(max(u[i], u_min), u_max)
        speeds[i] = speed_max * math.sqrt(u[i])
    for j in range(4):
        achieved = 0.0
        for i in range(n):
            achieved += effectiveness[j, i] * u[i]
        unallocated[j] = control[j] - achieved


# An ``Allocator``'s numbers live in one float64 buffer (``_views`` splits it) that the
# compiled call takes whole: each array argument costs a call ~0.1 µs to unbox.
_AT_SCALE, _AT_CONTROL, _AT_UNALLOCATED, _AT_LIMITS, _AT_MIX = 0, 4, 8, 12, 15


def _buffer_size(rotors: int) -> int:
    return _AT_MIX + 11 * rotors  # the mix (n, 4), the effectiveness (4, n), scratch (3 n)


@njit(cache=True, inline="always")
def _views(buffer, rotors):
    """(scale, control, unallocated, (u_min, u_max, speed_max), mix, effectiveness,
    scratch) of an allocator's buffer, as views."""
    at_effectiveness = _AT_MIX + 4 * rotors
    at_scratch = at_effectiveness + 4 * rotors
    return (
        buffer[_AT_SCALE:_AT_CONTROL], buffer[_AT_CONTROL:_AT_UNALLOCATED],
        buffer[_AT_UNALLOCATED:_AT_LIMITS], buffer[_AT_LIMITS:_AT_MIX],
        buffer[_AT_MIX:at_effectiveness].reshape((rotors, 4)),
        buffer[at_effectiveness:at_scratch].reshape((4, rotors)),
        buffer[at_scratch:at_scratch + 3 * rotors],
    )  # fmt: skip


@njit(cache=True)
def _allocate_wrench(thrust, torque, buffer, speeds):
    """``_allocate`` of the wrench (thrust N, torques N m) normalised by the buffer's scale
    into its control, the speeds into ``speeds``: one compiled call per allocation (an array
    returned to Python costs more than one passed in)."""
    scale, control, unallocated, limits, mix, effectiveness, scratch = _views(
        buffer, speeds.shape[0]
    )
    u_min, u_max, speed_max = limits[0], limits[1], limits[2]
    control[0] = thrust * scale[0]
    for k in range(3):
        control[1 + k] = torque[k] * scale[1 + k]
    _allocate(control, mix, effectiveness, u_min, u_max, speed_max, unallocated, speeds, scratch)


_F64 = np.dtype(np.float64)


@dataclass(frozen=True)
class Saturation:
    """Which axes (thrust, roll, pitch, yaw) the last allocation could not deliver, by sign.

    ``positive[k]``: axis *k* got less than a positive-going demand (more would saturate
    further); ``negative[k]``: likewise for negative. PX4's rate controller freezes the
    integrator in that direction (``RateControl::updateIntegral``).
    """

    positive: tuple[bool, bool, bool, bool]
    negative: tuple[bool, bool, bool, bool]

    @property
    def any(self) -> bool:
        return any(self.positive) or any(self.negative)

    def axis(self, name: str) -> tuple[bool, bool]:
        """``(positive, negative)`` for one of ``AXES``."""
        k = AXES.index(name)
        return self.positive[k], self.negative[k]


class Allocator:
    """Thrust and FRD torques to rotor speeds (rad/s, PX4 motor order) with PX4's
    sequential desaturation (airmode disabled); see the module docstring.

    ``saturation`` says which axes the last call could not deliver; ``achieved_thrust_n``
    and ``achieved_torque_frd_nm`` give what it did deliver (before motor dynamics).
    """

    def __init__(self, airframe: Airframe) -> None:
        speed_max = airframe.rotor_speed_max_radps
        # Effectiveness of normalised rotor thrust u = ω²/ω_max² on [T, τx, τy, τz].
        effectiveness = airframe.allocation_matrix() * speed_max**2
        mix = np.linalg.inv(effectiveness)
        n = mix.shape[0]
        roll_pitch = math.sqrt(max(mix[:, 1] @ mix[:, 1], mix[:, 2] @ mix[:, 2]) / (n / 2.0))
        self.rotors = n
        #: The allocator's numbers, which its compiled call takes whole (``_views``).
        self.buffer = np.zeros(_buffer_size(n))
        self._scale, self._control, self._unallocated, limits, self._mix, self._effectiveness, _ = (
            _views(self.buffer, n)
        )
        # Physical units per normalised unit of each axis, as PX4 normalises its mix.
        self._scale[:] = (np.mean(np.abs(mix[:, 0])), roll_pitch, roll_pitch, np.max(mix[:, 3]))
        self._mix[:, :] = mix / self._scale
        self._effectiveness[:, :] = effectiveness * self._scale[:, None]
        # u_min, u_max, the speed at u = 1
        limits[:] = ((airframe.rotor_speed_min_radps / speed_max) ** 2, 1.0, speed_max)

    @property
    def normalised_unit(self) -> np.ndarray:
        """[N, N m, N m, N m] per PX4-normalised unit of thrust, roll, pitch, yaw.

        Normalised thrust 1 is every rotor at full thrust; normalised roll/pitch/yaw 1 is what
        PX4's normalised mix makes of a torque setpoint of 1 on this airframe.
        """
        return 1.0 / self._scale

    def rotor_speeds(self, thrust_n: float, torque_frd_nm: np.ndarray) -> np.ndarray:
        """Rotor speed commands (rad/s) within the limits; non-finite demands give NaN speeds."""
        if type(torque_frd_nm) is not np.ndarray or torque_frd_nm.dtype is not _F64:
            torque_frd_nm = np.asarray(torque_frd_nm, dtype=float)
        speeds = np.empty(self.rotors)
        _allocate_wrench(float(thrust_n), torque_frd_nm, self.buffer, speeds)
        return speeds

    @property
    def saturation(self) -> Saturation:
        un = self._unallocated
        torque_short = un[1] ** 2 + un[2] ** 2 + un[3] ** 2 >= _ACHIEVED_TOLERANCE
        thrust_short = un[0] ** 2 >= _ACHIEVED_TOLERANCE
        short = (thrust_short, torque_short, torque_short, torque_short)
        # Per axis, a tolerance rather than PX4's FLT_EPSILON: float64 round-off must not flag
        # an axis that was delivered while another one was not.
        tol = math.sqrt(_ACHIEVED_TOLERANCE) * 1e-2
        positive = tuple(bool(short[k] and un[k] > tol) for k in range(4))
        negative = tuple(bool(short[k] and un[k] < -tol) for k in range(4))
        return Saturation(positive, negative)  # type: ignore[arg-type]

    @property
    def achieved_thrust_n(self) -> float:
        return float((self._control[0] - self._unallocated[0]) / self._scale[0])

    @property
    def achieved_torque_frd_nm(self) -> np.ndarray:
        return (self._control[1:] - self._unallocated[1:]) / self._scale[1:]
