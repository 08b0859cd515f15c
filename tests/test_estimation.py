"""State estimators: EKF accuracy and consistency, the thesis channel KFs, raw measurements.

Flights use the real plant and sensor suite; the PD controller flies on the TRUE state and
the estimators run alongside on the sensor readings, so estimator errors cannot feed back.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_are, solve_discrete_lyapunov
from scipy.signal import cont2discrete
from scipy.stats import chi2

from flightstack.airframe import load_airframe
from flightstack.controllers.pd import pd_controller
from flightstack.estimation import (
    THESIS_Q,
    THESIS_R,
    ChannelKalman,
    Ekf,
    EkfParams,
    RawMeasurements,
    StateEstimator,
    channel_filter,
    channel_model,
)
from flightstack.frames import quat_conjugate, quat_from_euler, quat_multiply, quat_to_dcm
from flightstack.geodetic import ned_to_geodetic
from flightstack.measurements import GpsFix, ImuSample, MagSample, SensorReadings
from flightstack.reference import Helix, Hover, Reference
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.plant import Plant
from sitl.sensors import GpsNoise, ImuNoise, SensorSuite, isa_altitude_m, isa_pressure_pa

DT_S = 0.004  # plant step = IMU period (250 Hz)
HOVER = Hover((0.0, 0.0, -5.0))
HELIX = Helix((-3.0, 0.0, -5.0), radius_m=3.0, period_s=20.0, start_s=2.0)
#: RTK accuracy with the Gauss–Markov part folded into white noise: the EKF's own error
#: model (it does not model correlated GNSS error), for the consistency test.
WHITE_RTK = GpsNoise(0.02, 0.0, 0.035, 0.0, 20.0, 0.02, 0.03, 6, 20)
MATCHED_RTK = EkfParams(
    gps_vel_std_mps=0.02,
    gps_vel_vertical_std_mps=0.03,
    baro_std_m=0.1,
    accel_bias_walk_mps3_rthz=6.0e-3,  # the sim's; the default is larger (see ekf docstring)
)
#: The default sim IMU has no turn-on bias: a calibrated accelerometer prior (see
#: test_ekf_converges_from_wrong_initial_state for why it matters to the tilt).
CALIBRATED = EkfParams(init_accel_bias_std_mps2=0.05)


def rotation_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Body-frame rotation vector δθ with q_true = q_est ⊗ Exp(δθ) (the EKF's error)."""
    dq = quat_multiply(quat_conjugate(q_est), q_true)
    if dq[0] < 0.0:
        dq = -dq
    n = float(np.linalg.norm(dq[1:]))
    return 2.0 * dq[1:] if n < 1e-12 else 2.0 * math.atan2(n, dq[0]) * dq[1:] / n


@dataclass
class Flight:
    time_s: np.ndarray
    pos_err_m: np.ndarray  # (E, T, 3) truth - estimate
    vel_err_mps: np.ndarray
    att_err_rad: np.ndarray  # rotation vectors
    omega_err_radps: np.ndarray
    nees: np.ndarray  # (T,) for the EKF at index 0 when requested, else empty
    suite: SensorSuite


def fly(
    estimators: list[StateEstimator],
    reference: Reference,
    duration_s: float,
    seed: int = 1,
    gps: GpsNoise | None = None,
    imu: ImuNoise | None = None,
    on_first=None,
    nees_every: int = 0,
) -> Flight:
    frame = load_airframe("iris")
    plant = Plant(frame, dt_s=DT_S)
    x0 = np.zeros(dynamics.STATE_SIZE)
    x0[dynamics.POS] = reference(0.0).pos_ned_m
    x0[dynamics.QUAT] = (1.0, 0.0, 0.0, 0.0)
    x0[dynamics.ROTORS] = frame.hover_rotor_speed_radps  # start in hover, not on the ground
    plant.reset(x0)
    suite = SensorSuite(np.random.default_rng(seed), gps_noise=gps or GpsNoise.rtk(), imu_noise=imu)
    controller = pd_controller(frame)
    controller.reset()
    steps = round(duration_s / DT_S)
    n = len(estimators)
    errs = {k: np.zeros((n, steps, 3)) for k in ("p", "v", "a", "w")}
    times, nees = np.zeros(steps), []
    for k in range(steps):
        truth = plant.state
        readings = suite.sample(plant.time_s, truth, plant.specific_force_frd_mps2)
        if k == 0 and on_first is not None:
            on_first(truth, plant.time_s)
        times[k] = plant.time_s
        for i, est in enumerate(estimators):
            est.update(readings)
            s = est.state
            errs["p"][i, k] = truth.pos_ned_m - s.pos_ned_m
            errs["v"][i, k] = truth.vel_ned_mps - s.vel_ned_mps
            errs["a"][i, k] = rotation_error(s.q_frd_to_ned, truth.q_frd_to_ned)
            errs["w"][i, k] = truth.omega_frd_radps - s.omega_frd_radps
        if nees_every and k % nees_every == 0 and estimators[0].initialised:
            nees.append((plant.time_s, ekf_nees(estimators[0], truth, suite)))
        plant.step(controller.update(truth, reference(plant.time_s), DT_S))
    return Flight(times, errs["p"], errs["v"], errs["a"], errs["w"], np.array(nees), suite)


def ekf_nees(ekf: Ekf, truth: VehicleState, suite: SensorSuite) -> float:
    """NEES of all 16 error states against the simulator's true values."""
    alt_m = suite.home.alt_m - truth.pos_ned_m[2]
    true_baro_bias_m = isa_altitude_m(isa_pressure_pa(alt_m) + suite.baro.drift_pa) - alt_m
    e = np.concatenate(
        (
            truth.pos_ned_m - ekf.pos_ned_m,
            truth.vel_ned_mps - ekf.vel_ned_mps,
            rotation_error(ekf.q_frd_to_ned, truth.q_frd_to_ned),
            suite.imu.gyro_bias_frd_radps - ekf.gyro_bias_frd_radps,
            suite.imu.accel_bias_frd_mps2 - ekf.accel_bias_frd_mps2,
            [true_baro_bias_m - ekf.baro_bias_m],
        )
    )
    return float(e @ np.linalg.solve(ekf.covariance, e))


def rms(x: np.ndarray, axis=0) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(x) ** 2, axis=axis))


# ---------------------------------------------------------------- interface


def test_every_estimator_implements_the_protocol():
    for est in (Ekf(), ChannelKalman(), RawMeasurements()):
        assert isinstance(est, StateEstimator)
        assert isinstance(est.state, VehicleState)
        est.reset()


# ---------------------------------------------------------------- thesis channel KF


def test_thesis_kf_matrices_and_exact_discretisation():
    np.testing.assert_array_equal(THESIS_Q, np.diag([0.01, 0.01]))  # eq. 4.59
    np.testing.assert_array_equal(THESIS_R, [[0.1]])
    iris = load_airframe("iris")
    j, c = iris.inertia_kgm2[0], iris.rotational_drag_nmspr[0]
    a, b, cm, d = channel_model(j, c)  # eq. 3.36
    np.testing.assert_allclose(a, [[0.0, 1.0], [0.0, -c / j]])
    np.testing.assert_allclose(b, [[0.0], [0.5 / j]])
    np.testing.assert_array_equal(cm, [[1.0, 0.0]])
    np.testing.assert_array_equal(d, [[0.0]])
    for dt in (0.004, 0.01):
        kf = channel_filter(j, c, dt)
        np.testing.assert_allclose(kf.F, expm(a * dt), rtol=1e-12)
        fd, gd, *_ = cont2discrete((a, b, cm, d), dt, method="zoh")
        np.testing.assert_allclose(kf.F, fd, rtol=1e-10)
        np.testing.assert_allclose(kf.B, gd, rtol=1e-10)
        np.testing.assert_array_equal(kf.Q, THESIS_Q)
        np.testing.assert_array_equal(kf.R, THESIS_R)
    # Q read as a continuous density instead: Van Loan, ≈ Q dt for a short step.
    cont = channel_filter(j, c, 0.004, q_is_discrete=False)
    np.testing.assert_allclose(np.diag(cont.Q), [0.01 * 0.004, 0.01 * 0.004], rtol=0.01)


def test_thesis_kf_steady_state_gives_the_claimed_noise_reduction():
    """Table 4.2 claims 0.085 → 0.032 rad (ratio 0.38); the 4.59 filter's white-noise gain."""
    kf = channel_filter(0.029125, 0.002, 0.004)
    p = solve_discrete_are(kf.F.T, kf.H.T, kf.Q, kf.R)
    k = p @ kf.H.T / (kf.H @ p @ kf.H.T + kf.R)
    closed = (np.eye(2) - k @ kf.H) @ kf.F
    x = solve_discrete_lyapunov(closed, k @ k.T)
    ratio = math.sqrt(x[0, 0])
    assert 0.35 < ratio < 0.45, ratio


def test_channel_kalman_filters_the_raw_channels_without_adding_error():
    raw, ckf = RawMeasurements(), ChannelKalman()
    f = fly([raw, ckf], HELIX, 8.0, seed=3)
    after = f.time_s > 1.0
    raw_att = rms(f.att_err_rad[0, after])
    ckf_att = rms(f.att_err_rad[1, after])
    # The raw attitude is the strapdown gyro integral: smooth, its error is the alignment's
    # (a constant), which no per-channel filter can see. The KF must not add to it.
    assert np.all(ckf_att < raw_att + 0.002), (raw_att, ckf_att)
    # Body rates: the gyro, filtered; no worse than its 0.003 rad/s white noise.
    assert np.all(rms(f.omega_err_radps[1, after]) < 0.004), rms(f.omega_err_radps[1, after])
    # Position and velocity pass through from the GNSS fix, as the thesis filters attitude.
    np.testing.assert_array_equal(f.pos_err_m[0], f.pos_err_m[1])


# ---------------------------------------------------------------- raw measurements


def test_raw_measurements_unbiased_at_rest():
    suite = SensorSuite(np.random.default_rng(7), gps_noise=GpsNoise.rtk())
    q_true = quat_from_euler(0.1, -0.05, 1.2)
    truth = VehicleState(np.array([2.0, -1.0, -3.0]), np.zeros(3), q_true, np.zeros(3))
    specific_force = quat_to_dcm(q_true).T @ np.array([0.0, 0.0, -9.80665])  # at rest
    raw = RawMeasurements()
    att, pos, vel, omega = [], [], [], []
    for k in range(2000):
        raw.update(suite.sample(k * DT_S, truth, specific_force))
        s = raw.state
        att.append(rotation_error(s.q_frd_to_ned, q_true))
        pos.append(s.pos_ned_m - truth.pos_ned_m)
        vel.append(s.vel_ned_mps)
        omega.append(s.omega_frd_radps)
    att, pos = np.array(att[25:]), np.array(pos[25:])
    # The attitude is the TRIAD of the first sample (white noise 0.003 rad tilt, 0.011 rad
    # heading per sample: within 4σ), then the gyro integral: it stays put (noise 0.003
    # rad/s per sample integrates to < 0.001 rad over 8 s).
    first = att[0]
    assert np.all(np.abs(first) < 4 * np.array([0.003, 0.003, 0.011])), first
    assert np.all(np.abs(att - first).max(axis=0) < 0.002), np.abs(att - first).max(axis=0)
    assert raw.aligned
    # RTK: 2 cm / 3.5 cm 1σ, mostly Gauss–Markov with τ = 20 s, so an 8-s mean is one draw.
    assert np.all(np.abs(pos.mean(axis=0)) < 3 * np.array([0.02, 0.02, 0.035])), pos.mean(0)
    assert np.abs(np.mean(vel, axis=0)).max() < 0.01
    assert np.abs(np.mean(omega, axis=0)).max() < 0.001


def test_raw_attitude_follows_the_gyro_in_accelerated_flight():
    """A banked helix: TRIAD would read nearly level; the strapdown attitude does not."""
    raw = RawMeasurements()
    f = fly([raw], HELIX, 8.0, seed=2)
    err_deg = np.degrees(np.linalg.norm(f.att_err_rad[0], axis=1))
    assert err_deg.max() < 1.0, err_deg.max()
    # Rates and the GNSS position are the raw samples.
    assert rms(f.omega_err_radps[0]).max() < 0.004


def test_ekf_output_predictor_smooths_corrections():
    """The reported state does not jump at the 10 Hz GNSS corrections; the filter's does."""
    ekf = Ekf()
    frame = load_airframe("iris")
    plant = Plant(frame, dt_s=DT_S)
    x0 = np.zeros(dynamics.STATE_SIZE)
    x0[dynamics.POS] = HELIX(0.0).pos_ned_m
    x0[dynamics.QUAT] = (1.0, 0.0, 0.0, 0.0)
    x0[dynamics.ROTORS] = frame.hover_rotor_speed_radps
    plant.reset(x0)
    suite = SensorSuite(np.random.default_rng(6), gps_noise=GpsNoise.rtk())
    controller = pd_controller(frame)
    out_v, filt_v = [], []
    for _ in range(round(6.0 / DT_S)):
        truth = plant.state
        ekf.update(suite.sample(plant.time_s, truth, plant.specific_force_frd_mps2))
        out_v.append(ekf.state.vel_ned_mps)
        filt_v.append(ekf.filter_state.vel_ned_mps)
        plant.step(controller.update(truth, HELIX(plant.time_s), DT_S))
    out_jerk = np.abs(np.diff(np.array(out_v)[500:], 2, axis=0)).max()
    filt_jerk = np.abs(np.diff(np.array(filt_v)[500:], 2, axis=0)).max()
    assert out_jerk < 0.3 * filt_jerk, (out_jerk, filt_jerk)
    # The offsets decay: output and filter agree to within a few mm/s on average.
    assert rms(np.array(out_v)[500:] - np.array(filt_v)[500:]).max() < 0.015


# ---------------------------------------------------------------- EKF


def test_ekf_initialises_itself_from_the_first_readings():
    suite = SensorSuite(np.random.default_rng(2), gps_noise=GpsNoise.rtk())
    q_true = quat_from_euler(0.05, 0.08, -2.5)
    truth = VehicleState(np.array([1.0, 2.0, -4.0]), np.zeros(3), q_true, np.zeros(3))
    f_body = quat_to_dcm(q_true).T @ np.array([0.0, 0.0, -9.80665])
    ekf = Ekf()
    assert not ekf.initialised
    ekf.update(suite.sample(0.0, truth, f_body))
    assert ekf.initialised  # the first instant has IMU, GNSS and mag
    assert np.degrees(np.linalg.norm(rotation_error(ekf.state.q_frd_to_ned, q_true))) < 1.5
    assert np.linalg.norm(ekf.state.pos_ned_m - truth.pos_ned_m) < 0.2
    for k in range(1, 500):
        ekf.update(suite.sample(k * DT_S, truth, f_body))
    assert np.degrees(np.linalg.norm(rotation_error(ekf.state.q_frd_to_ned, q_true))) < 0.5
    assert ekf.covariance.shape == (16, 16)


def test_ekf_converges_from_wrong_initial_state_on_a_helix():
    """5 m, 30° heading and 0.02 rad/s gyro-bias errors at start; then cm and sub-degree.

    With EKF2's 0.2 m/s² accelerometer-bias prior instead of ``CALIBRATED``, the tilt wanders
    up to ~1.3° in this constant-heading helix: horizontal accel bias and tilt are not
    separable without heading changes, and the filter's σ says so (NEES stays consistent).
    """
    ekf = Ekf(params=CALIBRATED)
    bias_offset = np.array([0.02, -0.02, 0.02])

    def start_wrong(truth: VehicleState, time_s: float) -> None:
        q_wrong = quat_multiply(quat_from_euler(0.0, 0.0, math.radians(30.0)), truth.q_frd_to_ned)
        wrong = VehicleState(
            truth.pos_ned_m + np.array([5.0, 0.0, 0.0]), truth.vel_ned_mps, q_wrong
        )
        ekf.initialize(wrong, time_s, gyro_bias_frd_radps=bias_offset, pos_std_m=5.0)

    f = fly([ekf], HELIX, 30.0, seed=11, on_first=start_wrong)
    settled = f.time_s > 10.0
    horizontal = rms(f.pos_err_m[0, settled, :2])
    vertical = rms(f.pos_err_m[0, settled, 2])
    assert np.all(horizontal < 3 * 0.020), horizontal  # RTK eph 2 cm
    assert vertical < 3 * 0.035, vertical  # RTK epv 3.5 cm
    att_deg = np.degrees(np.linalg.norm(f.att_err_rad[0, settled], axis=1))
    assert att_deg.max() < 1.0, att_deg.max()
    bias_err = ekf.gyro_bias_frd_radps - f.suite.imu.gyro_bias_frd_radps
    assert np.abs(bias_err).max() < 0.002, bias_err  # from 0.02
    assert rms(f.omega_err_radps[0, settled]).max() < 0.005  # gyro white noise 0.003
    assert rms(f.vel_err_mps[0, settled]).max() < 0.05
    assert ekf.stats.rejected_gate["gps"] < 5  # the start is inside the 5σ gate


def test_ekf_nees_consistent_with_covariance():
    """Time-averaged NEES of the 16 error states over independent runs, GNSS error white.

    Samples within a run are correlated, so the bound treats each run as one independent
    χ²(16) draw: mean NEES over R runs ∈ χ²(16 R) 95 % interval / R.
    """
    means = []
    for seed in (21, 22, 23):
        ekf = Ekf(params=MATCHED_RTK)
        f = fly([ekf], HELIX, 16.0, seed=seed, gps=WHITE_RTK, nees_every=25)
        t, nees = f.nees[:, 0], f.nees[:, 1]
        means.append(nees[t > 4.0].mean())
    runs, dim = len(means), 16
    low, high = chi2.ppf([0.025, 0.975], dim * runs) / runs
    assert low < np.mean(means) < high, (means, low, high)


def test_ekf_errors_scale_with_gnss_accuracy():
    errors = {}
    for name, gps in (("rtk", GpsNoise.rtk()), ("standard", GpsNoise.standard())):
        ekf = Ekf(params=CALIBRATED)
        f = fly([ekf], HOVER, 20.0, seed=5, gps=gps)
        settled = f.time_s > 5.0
        errors[name] = float(rms(f.pos_err_m[0, settled, :2].ravel()))
        # Each preset's error is of the order of its eph (correlated error is not averaged).
        assert 0.2 * gps.horizontal_std_m < errors[name] < 2.0 * gps.horizontal_std_m, errors
    ratio = errors["standard"] / errors["rtk"]
    assert 5.0 < ratio < 125.0, ratio  # eph ratio 25


def test_ekf_deterministic_for_a_seed():
    a, b, c = Ekf(), Ekf(), Ekf()
    fa = fly([a], HOVER, 2.0, seed=4)
    fb = fly([b], HOVER, 2.0, seed=4)
    fc = fly([c], HOVER, 2.0, seed=5)
    np.testing.assert_array_equal(fa.pos_err_m, fb.pos_err_m)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert not np.array_equal(fa.pos_err_m, fc.pos_err_m)


def test_ekf_predict_cost():
    ekf = Ekf()
    ekf.initialize(VehicleState(), 0.0)
    samples = [
        SensorReadings(ImuSample((k + 1) * DT_S, np.array([0, 0, -9.8]), np.zeros(3)), *[None] * 3)
        for k in range(2000)
    ]
    for r in samples[:200]:
        ekf.update(r)
    started = time.perf_counter()
    for r in samples[200:]:
        ekf.update(r)
    per_call_us = (time.perf_counter() - started) / 1800 * 1e6
    assert per_call_us < 500.0, per_call_us  # ≈ 45 µs measured; loose for loaded machines


# ---------------------------------------------------------------- bad and late input


def _at_rest_suite(seed: int = 9):
    suite = SensorSuite(np.random.default_rng(seed), gps_noise=GpsNoise.rtk())
    truth = VehicleState(np.array([0.0, 0.0, -2.0]), np.zeros(3), quat_from_euler(0, 0, 0.5))
    f_body = quat_to_dcm(truth.q_frd_to_ned).T @ np.array([0.0, 0.0, -9.80665])
    return suite, truth, f_body


def _run_at_rest(est, suite, truth, f_body, k0: int, k1: int) -> None:
    for k in range(k0, k1):
        est.update(suite.sample(k * DT_S, truth, f_body))


def test_non_finite_samples_are_skipped_without_poisoning_the_state():
    suite, truth, f_body = _at_rest_suite()
    estimators = [Ekf(), ChannelKalman(), RawMeasurements()]
    for est in estimators:
        _run_at_rest(est, suite, truth, f_body, 0, 250)
        suite.reset()
    t = 250 * DT_S
    _, lon, alt = ned_to_geodetic(truth.pos_ned_m)
    nan3 = np.array([np.nan, 0.0, 0.0])
    bad = SensorReadings(
        ImuSample(t, nan3, np.zeros(3)),
        GpsFix(t, float("nan"), lon, alt, np.zeros(3), 0.5, 1.0, 3, 10),
        None,
        MagSample(t, np.array([np.inf, 0.0, 0.0])),
    )
    for est in estimators:
        before = est.state
        est.update(bad)
        after = est.state
        for name in ("pos_ned_m", "vel_ned_mps", "q_frd_to_ned", "omega_frd_radps"):
            assert np.all(np.isfinite(getattr(after, name)))
            np.testing.assert_array_equal(getattr(after, name), getattr(before, name))
    ekf = estimators[0]
    assert ekf.stats.rejected_bad == {"imu": 1, "gps": 1, "baro": 0, "mag": 1}
    assert np.all(np.isfinite(ekf.covariance))
    # It carries on with good samples.
    suite2, *_ = _at_rest_suite(10)
    for k in range(251, 500):
        ekf.update(suite2.sample(k * DT_S, truth, f_body))
    assert np.linalg.norm(ekf.state.pos_ned_m - truth.pos_ned_m) < 1.5


def test_out_of_order_samples_are_dropped():
    suite, truth, f_body = _at_rest_suite()
    ekf, raw = Ekf(), RawMeasurements()
    for est in (ekf, raw):
        _run_at_rest(est, suite, truth, f_body, 0, 250)
        suite.reset()
    t_now = ekf.time_s
    lat, lon, alt = ned_to_geodetic(truth.pos_ned_m + np.array([30.0, 0.0, 0.0]))
    late = SensorReadings(
        ImuSample(t_now - 0.1, np.array([0.0, 0.0, -9.8]), np.array([1.0, 1.0, 1.0])),
        GpsFix(t_now - 0.5, lat, lon, alt, np.zeros(3), 0.5, 1.0, 3, 10),
        None,
        None,
    )
    before_ekf, before_raw = ekf.state, raw.state
    ekf.update(late)
    raw.update(late)
    assert ekf.time_s == t_now
    assert ekf.stats.rejected_stale["imu"] == 1 and ekf.stats.rejected_stale["gps"] == 1
    np.testing.assert_array_equal(ekf.state.pos_ned_m, before_ekf.pos_ned_m)
    np.testing.assert_array_equal(raw.state.pos_ned_m, before_raw.pos_ned_m)
    np.testing.assert_array_equal(raw.state.omega_frd_radps, before_raw.omega_frd_radps)


def test_gnss_glitch_is_gated_and_a_persistent_offset_resets_position():
    suite, truth, f_body = _at_rest_suite()
    ekf = Ekf()
    _run_at_rest(ekf, suite, truth, f_body, 0, 500)
    shifted = VehicleState(
        truth.pos_ned_m + np.array([20.0, 0.0, 0.0]), truth.vel_ned_mps, truth.q_frd_to_ned
    )
    for k in range(500, 525):  # one fix, 20 m off
        ekf.update(suite.sample(k * DT_S, shifted if k == 500 else truth, f_body))
    assert ekf.stats.rejected_gate["gps"] >= 1
    assert np.linalg.norm(ekf.state.pos_ned_m - truth.pos_ned_m) < 0.5
    # The truth really moved (a GNSS jump that stays): after 5 s of rejections, reset.
    for k in range(525, 525 + 250 * 7):
        ekf.update(suite.sample(k * DT_S, shifted, f_body))
    assert ekf.stats.resets["gps"] == 1
    assert np.linalg.norm(ekf.state.pos_ned_m - shifted.pos_ned_m) < 1.5


@pytest.mark.parametrize("mag_mode", ["heading", "3axis"])
def test_ekf_heading_from_magnetometer(mag_mode):
    suite, truth, f_body = _at_rest_suite()
    ekf = Ekf(params=EkfParams(mag_mode=mag_mode))
    ekf.initialize(
        VehicleState(truth.pos_ned_m, np.zeros(3), quat_from_euler(0.0, 0.0, 0.2)), 0.0
    )  # 0.3 rad off
    _run_at_rest(ekf, suite, truth, f_body, 1, 750)
    err_body = rotation_error(ekf.state.q_frd_to_ned, truth.q_frd_to_ned)
    heading_err = (quat_to_dcm(truth.q_frd_to_ned) @ err_body)[2]  # about world down
    assert abs(math.degrees(heading_err)) < 0.2, heading_err
    assert np.degrees(np.linalg.norm(err_body)) < 1.0, err_body


def test_covariance_prediction_is_the_dense_transition_product():
    """``_propagate`` multiplies by F's blocks only: the same P' = F P Fᵀ + Q dt as the dense
    transition matrix of Solà 7.2.3 (eq. 269–270)."""
    from flightstack.estimation import ekf as ekf_module
    from flightstack.frames import quat_to_dcm

    rng = np.random.default_rng(7)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, a = rng.normal(size=3), rng.normal(size=3)
    a_mat = rng.normal(size=(16, 16))
    P = a_mat @ a_mat.T
    q_rate, dt = rng.uniform(0, 1e-3, 16), 0.004

    def skew(v: np.ndarray) -> np.ndarray:
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    r = quat_to_dcm(q)
    F = np.eye(16)
    F[0:3, 3:6] = dt * np.eye(3)
    F[3:6, 6:9] = -r @ skew(a) * dt
    F[3:6, 12:15] = -r * dt
    F[6:9, 6:9] = np.eye(3) - skew(w) * dt
    F[6:9, 9:12] = -dt * np.eye(3)
    want = F @ P @ F.T + np.diag(q_rate * dt)
    got = P.copy()
    ekf_module._propagate(rng.normal(size=3), rng.normal(size=3), q, got, np.empty((16, 16)),
                          w, a, dt, q_rate)  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_compiled_imu_prediction_matches_the_step_by_step_reference():
    from flightstack.estimation import ekf as ekf_module

    rng = np.random.default_rng(2)
    for dt_total in (0.004, 0.013, 0.05):  # one step, and gaps split into several
        pos, vel = rng.normal(size=3), rng.normal(size=3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        a_mat = rng.normal(size=(16, 16))
        P = a_mat @ a_mat.T
        gyro, accel, prev_g, prev_a = (rng.normal(size=3) for _ in range(4))
        bg, ba = rng.normal(0, 0.01, 3), rng.normal(0, 0.1, 3)
        q_rate, offsets, taus = (
            rng.uniform(0, 1e-3, 16),
            rng.normal(size=(3, 3)),
            np.array([0.25, 0.0, 0.5]),
        )
        # Reference: the NumPy of the loop, calling the (already tested) _propagate.
        r_pos, r_vel, r_q, r_P = pos.copy(), vel.copy(), q.copy(), P.copy()
        w = 0.5 * (gyro + prev_g) - bg
        a = 0.5 * (accel + prev_a) - ba
        steps = max(1, math.ceil(dt_total / ekf_module._MAX_PREDICT_STEP_S))
        for _ in range(steps):
            r_q = ekf_module._propagate(
                r_pos, r_vel, r_q, r_P, np.eye(16), w, a, dt_total / steps, q_rate
            )
        r_off = offsets * np.array(
            [[math.exp(-dt_total / 0.25)], [0.0], [math.exp(-dt_total / 0.5)]]
        )
        q_new = ekf_module._imu_predict(
            pos, vel, q, P, np.eye(16), gyro, accel, prev_g, prev_a, bg, ba, dt_total, q_rate,
            offsets, taus,
        )  # fmt: skip
        for got, want in ((pos, r_pos), (vel, r_vel), (q_new, r_q), (P, r_P), (offsets, r_off)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_compiled_gated_correction_matches_the_numpy_formulas():
    from flightstack.estimation import ekf as ekf_module
    from flightstack.frames import quat_multiply

    rng = np.random.default_rng(4)
    for m in (1, 3, 6):
        a_mat = rng.normal(size=(16, 16))
        P = a_mat @ a_mat.T * 0.01 + np.eye(16) * 0.01
        H = rng.normal(size=(m, 16))
        R = np.diag(rng.uniform(0.01, 0.1, m))
        innov = rng.normal(0, 0.05, m)
        pos, vel, bg, ba = (rng.normal(size=3) for _ in range(4))
        q = np.array([1.0, 0.0, 0.0, 0.0])
        PHt = P @ H.T
        S = H @ PHt + R
        test_ref = innov**2 / np.diag(S)
        P_ref = P.copy()
        dx = ekf_module._joseph_update(P_ref, PHt, S, innov, H, R)
        q_ref = quat_multiply(q, ekf_module._quat_exp(dx[6:9]))
        q_ref /= np.linalg.norm(q_ref)
        expected = (pos + dx[:3], vel + dx[3:6], bg + dx[9:12], ba + dx[12:15])
        test = np.empty(m)
        f = _filter(P, pos, vel, q, bg, ba)  # the filter buffer the kernel works on
        f_P, f_pos, f_vel, f_q, f_bg, f_ba, _ = _filter_arrays(f)
        ok, d_baro = ekf_module._gated_correct(f, H, R, innov, 25.0, test)
        assert ok == bool(np.all(test_ref <= 25.0))
        np.testing.assert_allclose(test, test_ref, rtol=1e-12)
        if ok:
            np.testing.assert_allclose(f_P, P_ref, rtol=1e-10, atol=1e-14)
            np.testing.assert_allclose(f_q, q_ref, atol=1e-14)
            assert d_baro == pytest.approx(dx[15], rel=1e-12)
            for got, want in zip((f_pos, f_vel, f_bg, f_ba), expected, strict=True):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    # An innovation far outside the gate changes nothing.
    zero = np.zeros(3)
    f = _filter(np.eye(16), zero, zero, np.array([1.0, 0.0, 0.0, 0.0]), zero, zero)
    before = f.copy()
    ok, _ = ekf_module._gated_correct(
        f, np.eye(1, 16), np.eye(1), np.array([100.0]), 25.0, np.empty(1)
    )
    assert not ok and np.array_equal(f, before)


def _filter(P, pos, vel, q, bg, ba, offsets=None):
    """An EKF's filter buffer (``ekf._views`` names its parts) holding these arrays."""
    from flightstack.estimation import ekf as E

    f = np.zeros(E._FILTER_SIZE)
    views = E._views(f)
    for index, value in ((10, P), (0, pos), (1, vel), (2, q), (3, bg), (4, ba), (8, offsets)):
        if value is not None:
            views[index][...] = value
    return f


def _filter_arrays(f):
    """(P, pos, vel, q, bg, ba, offsets) of the filter buffer ``f``, as views."""
    from flightstack.estimation import ekf as E

    pos, vel, q, bg, ba, _, _, _, offsets, _, P, _ = E._views(f)
    return P, pos, vel, q, bg, ba, offsets


def _random_spd(rng, n=16):
    a = rng.normal(size=(n, n)) * 0.1
    return a @ a.T + np.eye(n) * 0.01


def test_scalar_correction_kernel_matches_the_dense_joseph_update():
    """``_scalar_correct`` (rank-one Joseph form) == ``_gated_correct`` with a 1-row H."""
    from flightstack.estimation import ekf as E

    rng = np.random.default_rng(21)
    for _ in range(50):
        P = _random_spd(rng)
        h = rng.normal(size=16)
        r, innov = float(rng.uniform(0.01, 1.0)), float(rng.normal())
        state = [rng.normal(size=3) for _ in range(4)]
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        f1, f2 = (_filter(P, state[0], state[1], q, state[2], state[3]) for _ in range(2))
        test = np.empty(1)
        ok1, b1 = E._gated_correct(f1, h[None, :], np.array([[r]]), np.array([innov]), 25.0,
                                   test)  # fmt: skip
        ok2, b2, t2 = E._scalar_correct(f2, h, r, innov, 25.0)
        assert ok1 == ok2 and t2 == pytest.approx(test[0], rel=1e-12)
        assert b2 == pytest.approx(b1, rel=1e-9, abs=1e-14)
        P1, *s1 = _filter_arrays(f1)
        P2, *s2 = _filter_arrays(f2)
        np.testing.assert_allclose(P2, P1, rtol=1e-9, atol=1e-12)
        for a, b in zip(s1, s2, strict=True):  # pos, vel, q, biases (offsets untouched)
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14)


def test_mag_heading_kernel_matches_the_reference_set_up():
    """``_mag_heading`` == the heading innovation, H and σ built in Python, then corrected."""
    from flightstack.estimation import ekf as E
    from flightstack.frames import quat_to_dcm

    rng = np.random.default_rng(22)
    for _ in range(50):
        P = _random_spd(rng)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        field_b = rng.normal(size=3) * 0.3
        decl = float(rng.uniform(-0.5, 0.5))
        r = quat_to_dcm(q)
        field_w = r @ field_b
        horizontal = math.hypot(field_w[0], field_w[1])
        innov = E._wrap_pi(decl - math.atan2(field_w[1], field_w[0]))
        H = np.zeros((1, 16))
        H[0, 6:9] = r[2, :]
        std = 5e-3 / horizontal
        state = [rng.normal(size=3) for _ in range(4)]
        f1, f2 = (_filter(P, state[0], state[1], q, state[2], state[3]) for _ in range(2))
        test = np.empty(1)
        ok1, _ = E._gated_correct(f1, H, np.array([[std**2]]), np.array([innov]), 1e6, test)
        status, t2, innov2, std2 = E._mag_heading(f2, field_b, decl, 5e-3, 1e6)
        assert status == int(ok1) and innov2 == pytest.approx(innov, abs=1e-12)
        assert std2 == pytest.approx(std, rel=1e-12) and t2 == pytest.approx(test[0], rel=1e-9)
        P1, _, _, q1, *_ = _filter_arrays(f1)
        P2, _, _, q2, *_ = _filter_arrays(f2)
        np.testing.assert_allclose(P2, P1, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(q2, q1, rtol=1e-12, atol=1e-14)


def test_output_offset_kernel_matches_the_reference():
    """``_carry_offsets`` == the output predictor's offsets computed with the frames module."""
    from flightstack.estimation import ekf as E
    from flightstack.frames import quat_conjugate, quat_multiply

    def quat_log(q):
        w, v = float(q[0]), q[1:]
        if w < 0.0:
            w, v = -w, -v
        s = math.sqrt(float(v @ v))
        return 2.0 * v if s < 1e-12 else (2.0 * math.atan2(s, w) / s) * v

    rng = np.random.default_rng(23)
    for _ in range(50):
        offsets = rng.normal(size=(3, 3)) * 0.1
        pos0, vel0, pos, vel = (rng.normal(size=3) for _ in range(4))
        q0, q = rng.normal(size=4), rng.normal(size=4)
        q0, q = q0 / np.linalg.norm(q0), q / np.linalg.norm(q)
        expected = offsets.copy()
        expected[0] += pos0 - pos
        expected[1] += vel0 - vel
        q_out = quat_multiply(E._quat_exp(expected[2]), q0)
        expected[2] = quat_log(quat_multiply(q_out, quat_conjugate(q)))
        f = _filter(np.eye(16), pos, vel, q, np.zeros(3), np.zeros(3), offsets)
        before = _filter(np.eye(16), pos0, vel0, q0, np.zeros(3), np.zeros(3))
        E._carry_offsets(f, before)
        carried = _filter_arrays(f)[6]
        np.testing.assert_allclose(carried, expected, rtol=1e-12, atol=1e-14)
        same = carried.copy()
        E._carry_offsets(f, f.copy())  # nothing moved: unchanged
        np.testing.assert_array_equal(carried, same)
