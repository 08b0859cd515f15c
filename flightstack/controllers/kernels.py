"""Compiled kernels of the sliding-mode loops: one numba call per loop update.

The Python classes in ``flightstack.controllers.sliding_mode`` (``SurfaceChannels``, the
switching laws, the two loops) are the reference implementation and stay the API; the loops
call these kernels for the known switching laws (``FixedGain``, ``FuzzyAdaptiveGain``) and
get the same numbers, operation for operation (tests/test_controller_kernels.py checks them
against each other on random inputs). A Python-level update spends ~100 µs on small NumPy
calls; the kernel does the same work in a few microseconds.

Layouts (all float64, C-contiguous):

- ``surf`` (4, 3): the surface's state, rows S, filtered Ṡ, d̂ and the switching gain k
  (the law's state row 0), updated in place when the loop's output is finite;
- ``table``: a loop's fixed numbers in one array (one argument: each array argument costs a
  compiled call ~0.1 µs to unbox), which ``_tables`` splits into views:
  - ``law`` (9, 3): rows slope a, γ_d, then the switching law's k0, k_min, k_max, rate,
    leak, s_scale, sdot_scale (fuzzy) or boundary layer φ in row 8 (saturated sign);
  - ``scal`` (9,): law code, Ṡ filter time constant, d_max, f_max of the fuzzy odd part,
    loop constants (position: mass, max approach speed, max tilt; attitude: unused), then
    the fuzzy system's 1/(2σ²) and output grid size G;
  - two loop vectors (3,): position: linear drag and unused; attitude: inertia and
    rotational drag;
  - the fuzzy system's tables (``FuzzySystem``): the 7 set centres, the output label of
    each of the 49 rule cells (as floats), the output memberships (7, G) and the centroid
    weights w_num and w_den (G each); then the working space of a loop update, so that its
    compiled call allocates no array for the surface and the fuzzy inference: the fuzzy
    inference's (``fuzzy.work_size``), the surface's (``N_SURFACE_WORK``) and the loop's
    own (``N_LOOP_WORK``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.airframe import STANDARD_GRAVITY_MPS2
from flightstack.controllers.fuzzy import _mamdani, work_size
from flightstack.frames import quat_from_dcm, quat_to_dcm

LAW_SIGN = 0.0  # FixedGain without a boundary layer: k·sign(S)
LAW_SAT = 1.0  # FixedGain with a boundary layer: k·sat(S/φ)
LAW_FUZZY = 2.0  # FuzzyAdaptiveGain: k·ψ(S, Ṡ), adaptive k

# Rows of ``surf`` and ``law``.
ROW_S, ROW_SDOT, ROW_DHAT, ROW_K = 0, 1, 2, 3
ROW_SLOPE, ROW_GAMMA = 0, 1
ROW_K0, ROW_KMIN, ROW_KMAX, ROW_RATE, ROW_LEAK, ROW_SSCALE, ROW_SDSCALE = 2, 3, 4, 5, 6, 7, 8
ROW_LAYER = 8
# Entries of ``scal``.
SC_LAW, SC_FILTER, SC_DMAX, SC_FMAX, SC_MASS, SC_VMAX, SC_TILT = 0, 1, 2, 3, 4, 5, 6
SC_INV_TWO_VAR, SC_GRID = 7, 8
N_SCAL = 9
# Offsets in ``table``, up to the fuzzy output memberships (whose size depends on G).
AT_LAW, AT_SCAL, AT_VEC_A, AT_VEC_B, AT_CENTRES, AT_LABELS = 0, 27, 36, 39, 42, 49
AT_OUT_MF = AT_LABELS + 49
N_FUZZY_SETS = 7


N_SURFACE_WORK = 18  # S, Ṡ, the switching term, normalised S and Ṡ, the fuzzy output (3 each)
N_LOOP_WORK = 15  # a loop's p, ṗ, ė, adapt (1.0 or 0.0) and r (3 each)


def table_size(grid_points: int) -> int:
    """The length of a loop's ``table`` for a fuzzy output grid of ``grid_points``."""
    fuzzy_work = work_size(N_FUZZY_SETS, grid_points)
    return AT_OUT_MF + (N_FUZZY_SETS + 2) * grid_points + fuzzy_work + N_SURFACE_WORK + N_LOOP_WORK


@njit(cache=True, inline="always")
def _tables(table):
    """The views of a loop's ``table`` (module docstring): law, scal, the two loop vectors,
    then the fuzzy centres, cell labels, output memberships, w_num and w_den, and the fuzzy
    inference's, the surface's and the loop's working space."""
    grid = int(table[AT_SCAL + SC_GRID])
    n = N_FUZZY_SETS
    at_w_num = AT_OUT_MF + n * grid
    at_work = at_w_num + 2 * grid
    at_surface_work = at_work + 4 * n + grid
    return (
        table[AT_LAW:AT_SCAL].reshape((9, 3)), table[AT_SCAL:AT_SCAL + N_SCAL],
        table[AT_VEC_A:AT_VEC_A + 3], table[AT_VEC_B:AT_VEC_B + 3],
        table[AT_CENTRES:AT_CENTRES + n], table[AT_LABELS:AT_OUT_MF],
        table[AT_OUT_MF:at_w_num].reshape((n, grid)), table[at_w_num:at_w_num + grid],
        table[at_w_num + grid:at_work], table[at_work:at_surface_work],
        table[at_surface_work:at_surface_work + N_SURFACE_WORK],
        table[at_surface_work + N_SURFACE_WORK:at_surface_work + N_SURFACE_WORK + N_LOOP_WORK],
    )  # fmt: skip


@njit(cache=True)
def surface_step(p, p_dot, e_dot, dt, adapt, primed, surf, table, pending, r):  # fmt: skip
    """``SurfaceChannels.update`` + the law's ``step``: the auxiliary control into ``r``, the
    state after the step into ``pending`` (4, 3), same rows as ``surf``."""
    law, scal, _, _, fz_c, fz_lab, fz_mf, fz_wn, fz_wd, fz_work, work, _ = _tables(table)
    fz_inv = scal[SC_INV_TWO_VAR]
    s, s_dot, term = work[0:3], work[3:6], work[6:9]
    s_norm, sd_norm, out = work[9:12], work[12:15], work[15:18]
    for i in range(3):
        s[i] = p[i] + e_dot[i]
        s_dot[i] = 0.0
    if primed:
        alpha = dt / (scal[SC_FILTER] + dt)
        for i in range(3):
            s_dot[i] = surf[ROW_SDOT, i] + alpha * (
                (s[i] - surf[ROW_S, i]) / dt - surf[ROW_SDOT, i]
            )
    code = scal[SC_LAW]
    if code == LAW_FUZZY:
        for i in range(3):
            s_norm[i] = s[i] / law[ROW_SSCALE, i]
            sd_norm[i] = s_dot[i] / law[ROW_SDSCALE, i]
        _mamdani(s_norm, sd_norm, fz_c, fz_inv, fz_lab, fz_mf, -1.5, 1.5, fz_wn, fz_wd, True, out,
                 fz_work)  # fmt: skip
        gain = -1.0 / scal[SC_FMAX]
        for i in range(3):
            shape = min(max(out[i] * gain, -1.0), 1.0)
            k = surf[ROW_K, i]
            term[i] = k * shape
            k_dot = law[ROW_RATE, i] * abs(s_norm[i]) - law[ROW_LEAK, i] * (k - law[ROW_K0, i])
            pending[ROW_K, i] = min(max(k + k_dot * dt, law[ROW_KMIN, i]), law[ROW_KMAX, i])
    else:
        for i in range(3):
            if code == LAW_SAT:
                shape = min(max(s[i] / law[ROW_LAYER, i], -1.0), 1.0)
            else:
                shape = np.sign(s[i])
            term[i] = surf[ROW_K, i] * shape
            pending[ROW_K, i] = surf[ROW_K, i]
    d_max = scal[SC_DMAX]
    for i in range(3):
        d = surf[ROW_DHAT, i]
        if adapt[i]:
            d = d - law[ROW_GAMMA, i] * s[i] * dt
        pending[ROW_DHAT, i] = min(max(d, -d_max), d_max)
        pending[ROW_S, i] = s[i]
        pending[ROW_SDOT, i] = s_dot[i]
        r[i] = p_dot[i] + term[i] - surf[ROW_DHAT, i]


@njit(cache=True)
def _finite3(r):
    return math.isfinite(r[0]) and math.isfinite(r[1]) and math.isfinite(r[2])


@njit(cache=True)
def attitude_step(q, w, q_t, thrust, rate_ff, dt, primed, surf, table, torque):  # fmt: skip
    """``SlidingModeAttitude.update`` (4.23–4.37; see sliding_mode's module docstring): the
    torque into ``torque`` and True, with ``surf`` committed; False (nothing changed) when an
    input or the output is not finite. ``table``'s loop vectors: inertia, rotational drag."""
    total = thrust + dt
    for i in range(4):
        total += q[i] + q_t[i]
    for i in range(3):
        total += w[i] + rate_ff[i]
    if not (math.isfinite(total) and dt > 0.0):
        return False
    # q_e = q̂⁻¹ ⊗ q_d, shortest way; e is its vector part (attitude_error_frd / 2).
    aw, ax, ay, az = q[0], -q[1], -q[2], -q[3]
    bw, bx, by, bz = q_t[0], q_t[1], q_t[2], q_t[3]
    ew = aw * bw - ax * bx - ay * by - az * bz
    qe = (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )
    sign2 = 2.0 * math.copysign(1.0, ew)
    law, _, inertia, rot_drag, _, _, _, _, _, _, _, work = _tables(table)
    p, p_dot, e_dot, adapt, r = work[0:3], work[3:6], work[6:9], work[9:12], work[12:15]
    for i in range(3):
        adapt[i] = 1.0
        e = 0.5 * (sign2 * qe[i])
        e_dot[i] = 0.5 * (rate_ff[i] - w[i])
        p[i] = law[ROW_SLOPE, i] * e
        p_dot[i] = law[ROW_SLOPE, i] * e_dot[i]
    pending = np.empty((4, 3))
    surface_step(p, p_dot, e_dot, dt, adapt, primed, surf, table, pending, r)
    j = inertia
    jw0, jw1, jw2 = j[0] * w[0], j[1] * w[1], j[2] * w[2]
    gyro = (w[1] * jw2 - w[2] * jw1, w[2] * jw0 - w[0] * jw2, w[0] * jw1 - w[1] * jw0)
    for i in range(3):
        torque[i] = 2.0 * j[i] * r[i] + gyro[i] + rot_drag[i] * w[i]
    if not _finite3(torque):
        return False
    surf[:, :] = pending
    return True


@njit(cache=True)
def desired_attitude(force, yaw_rad):
    """``geometry.desired_attitude``, compiled (thesis 4.5–4.7 as corrected)."""
    fx, fy, fz = force[0], force[1], force[2]
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    b30, b31, b32 = -fx / norm, -fy / norm, -fz / norm
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    b20, b21, b22 = -b32 * s, b32 * c, b30 * s - b31 * c
    n2 = math.sqrt(b20**2 + b21**2 + b22**2)
    b20, b21, b22 = b20 / n2, b21 / n2, b22 / n2
    b10 = b21 * b32 - b22 * b31
    b11 = b22 * b30 - b20 * b32
    b12 = b20 * b31 - b21 * b30
    rotation = np.empty((3, 3))
    rotation[0, 0], rotation[0, 1], rotation[0, 2] = b10, b20, b30
    rotation[1, 0], rotation[1, 1], rotation[1, 2] = b11, b21, b31
    rotation[2, 0], rotation[2, 1], rotation[2, 2] = b12, b22, b32
    return quat_from_dcm(rotation)


@njit(cache=True)
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def position_step(pos, vel, q, sp_pos, sp_vel, sp_acc, sp_jerk, yaw, yaw_rate, dt, primed,
                  saturated, surf, table, q_d, rate_ff):  # fmt: skip
    """``SlidingModePosition.update`` (4.8–4.22 in NED; see sliding_mode's module docstring):
    writes ``q_d`` and ``rate_ff``, commits ``surf`` and ``saturated`` and returns the thrust
    (N); returns NaN with nothing changed when an input or the output is not finite.
    ``table``'s first loop vector: the linear drag."""
    total = yaw + yaw_rate + dt
    for i in range(3):
        total += pos[i] + vel[i] + sp_pos[i] + sp_vel[i] + sp_acc[i] + sp_jerk[i]
    for i in range(4):
        total += q[i]
    if not (math.isfinite(total) and dt > 0.0):
        return math.nan
    law, scal, drag, _, _, _, _, _, _, _, _, work = _tables(table)
    mass = scal[SC_MASS]
    vmax = scal[SC_VMAX]
    p, p_dot, e_dot, adapt, r = work[0:3], work[3:6], work[6:9], work[9:12], work[12:15]
    for i in range(3):
        a = law[ROW_SLOPE, i]
        e = sp_pos[i] - pos[i]
        e_dot[i] = sp_vel[i] - vel[i]
        ae = a * e
        # a·e capped: a far target is approached at a bounded speed, without adapting d̂.
        p[i] = min(max(ae, -vmax), vmax)
        capped = abs(ae) > vmax
        p_dot[i] = 0.0 if capped else a * e_dot[i]
        adapt[i] = 0.0 if capped or saturated[i] else 1.0
    pending = np.empty((4, 3))
    surface_step(p, p_dot, e_dot, dt, adapt, primed, surf, table, pending, r)
    rot = quat_to_dcm(q)
    v_body = np.empty(3)
    for i in range(3):
        v_body[i] = drag[i] * (rot[0, i] * vel[0] + rot[1, i] * vel[1] + rot[2, i] * vel[2])
    acc = np.empty(3)
    for i in range(3):
        drag_comp = _dot3(rot[i], v_body) / mass  # 4.8's C_d ẋ, linear drag in body axes
        acc[i] = sp_acc[i] + r[i] + drag_comp
    # geometry.limit_tilt
    g = STANDARD_GRAVITY_MPS2
    lim = acc.copy()
    lim[2] = min(lim[2], 0.8 * g)
    lift = g - lim[2]
    horizontal = math.hypot(lim[0], lim[1])
    limit = lift * math.tan(scal[SC_TILT])
    if horizontal > limit:
        ratio = limit / horizontal
        lim[0] *= ratio
        lim[1] *= ratio
    force = np.empty(3)
    force[0] = mass * (lim[0] - 0.0)
    force[1] = mass * (lim[1] - 0.0)
    force[2] = mass * (lim[2] - g)
    thrust = max(-force[0] * rot[0, 2] - force[1] * rot[1, 2] - force[2] * rot[2, 2], 0.0)
    qd = desired_attitude(force, yaw)
    # Rate feed-forward from the reference jerk (Ḟ ≈ m·jerk) and the yaw rate.
    rot_d = quat_to_dcm(qd)
    b1 = rot_d[:, 0].copy()
    b2 = rot_d[:, 1].copy()
    b3 = rot_d[:, 2].copy()
    f_dot = np.empty(3)
    for i in range(3):
        f_dot[i] = mass * sp_jerk[i]
    b3_f = _dot3(b3, f_dot)
    f_norm = math.sqrt(_dot3(force, force))
    b3_dot = np.empty(3)
    for i in range(3):
        b3_dot[i] = -(f_dot[i] - b3[i] * b3_f) / f_norm
    ff0 = -_dot3(b2, b3_dot)
    ff1 = _dot3(b1, b3_dot)
    ff2 = yaw_rate * b3[2]
    total = thrust + ff0 + ff1 + ff2 + r[0] + r[1] + r[2]
    for i in range(4):
        total += qd[i]
    if not math.isfinite(total):
        return math.nan
    surf[:, :] = pending
    for i in range(3):
        saturated[i] = abs(lim[i] - acc[i]) > 1e-9
    if saturated[0] or saturated[1]:  # a tilt limit cuts both horizontal axes together
        saturated[0] = True
        saturated[1] = True
    for i in range(4):
        q_d[i] = qd[i]
    rate_ff[0], rate_ff[1], rate_ff[2] = ff0, ff1, ff2
    return thrust
