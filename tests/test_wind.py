"""Tests for sitl.wind: Dryden turbulence statistics, thesis gust (eq. 4.60), wind conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from sitl.wind import DrydenTurbulence, ThesisGust, Wind, WindSample, intensities
from sitl.wind.dryden import FT_M, second_order_step

W20 = 5.0  # m/s, the §2.5 table's case


def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def run_dryden(turb: DrydenTurbulence, n: int, dt_s: float, alt_m: float, v_mps: float):
    step = turb.step
    return np.array([step(dt_s, alt_m, v_mps) for _ in range(n)])


def rho_u(r: np.ndarray) -> np.ndarray:
    """Longitudinal Dryden autocorrelation, r = lag/τ."""
    return np.exp(-r)


def rho_vw(r: np.ndarray) -> np.ndarray:
    """Transverse Dryden autocorrelation (1 - r/2) e^{-r}, r = lag/τ."""
    return (1.0 - 0.5 * r) * np.exp(-r)


def _rho_lags(rho, x: float, n: int, extra: int = 0) -> tuple[np.ndarray, np.ndarray]:
    kmax = min(math.ceil(40.0 / x) + extra, n)
    k = np.arange(-kmax, kmax + 1)
    return k, rho(np.abs(k) * x)


def std_rel_sampling_error(rho, x: float, n: int) -> float:
    """1-σ relative error of the sample std of n correlated samples (lag step x = dt/τ).

    var(s²) ≈ (2σ⁴/n) Σ_k ρ_k², and δs/s = δ(s²)/(2 s²).
    """
    _, r = _rho_lags(rho, x, n)
    return 0.5 * math.sqrt(2.0 / n * float(np.sum(r * r)))


def bartlett_std(rho, x: float, m: int, n: int) -> float:
    """1-σ error of the sample autocorrelation at lag m (Bartlett's formula)."""
    # ρ at lags j, j + m, j - m for |j| <= kmax - m (ρ_k is even; _rho_lags covers ±kmax).
    k, r = _rho_lags(rho, x, n, extra=m)
    kmax = (len(k) - 1) // 2
    j = np.arange(-(kmax - m), kmax - m + 1) + kmax  # indices into r
    r0, rp, rn, rm = r[j], r[j + m], r[j - m], float(r[kmax + m])
    terms = r0**2 + rp * rn - 4.0 * rm * r0 * rn + 2.0 * r0**2 * rm**2
    return math.sqrt(float(np.sum(terms)) / n)


def autocorr(y: np.ndarray, m: int) -> float:
    y = y - y.mean()
    return float(np.dot(y[:-m], y[m:]) / (len(y) - m) / np.dot(y, y) * len(y))


# --- intensities: the table of reference/sim_control.md §2.5 ---------------------------------


@pytest.mark.parametrize(
    ("alt_m", "length_u_m", "length_w_m", "sigma_u_mps", "tau_u_s", "tau_w_s"),
    [
        (0.0, 23.1, 3.05, 0.98, 4.6, 0.61),
        (3.05, 23.1, 3.05, 0.98, 4.6, 0.61),
        (5.0, 36.6, 5.0, 0.97, 7.3, 1.0),
        (10.0, 67.4, 10.0, 0.94, 13.5, 2.0),
        (20.0, 116.0, 20.0, 0.90, 23.2, 4.0),
    ],
)
def test_intensities_reproduce_reference_table(
    alt_m, length_u_m, length_w_m, sigma_u_mps, tau_u_s, tau_w_s
):
    it = intensities(alt_m, W20)
    assert it.length_u_m == pytest.approx(length_u_m, abs=0.051 * max(1.0, length_u_m / 10))
    assert it.length_v_m == it.length_u_m
    assert it.length_w_m == pytest.approx(length_w_m, abs=0.006)
    assert it.sigma_u_mps == pytest.approx(sigma_u_mps, abs=0.005)
    assert it.sigma_v_mps == it.sigma_u_mps
    assert it.sigma_w_mps == pytest.approx(0.50, abs=1e-12)
    tau_u, tau_v, tau_w = it.time_constants_s(5.0)
    assert tau_u == pytest.approx(tau_u_s, abs=0.051)
    assert tau_v == tau_u
    assert tau_w == pytest.approx(tau_w_s, abs=0.006)


def test_intensities_clamp_and_method():
    assert intensities(-7.0, W20) == intensities(10 * FT_M, W20)  # below 10 ft: held
    assert intensities(1000.0, W20) == intensities(1000 * FT_M, W20)  # above 1000 ft: held
    assert DrydenTurbulence(rng(0), W20).intensities(8.0) == intensities(8.0, W20)
    assert intensities(8.0, 0.0).sigma_u_mps == 0.0


# --- exact discretisation -------------------------------------------------------------------


@pytest.mark.parametrize("x", np.logspace(-9, 2.5, 24))
def test_second_order_discretisation_preserves_unit_covariance(x):
    # P∞ = I for the normalised filter; exact discretisation means Φ Φᵀ + Q = I at any step.
    d = second_order_step(float(x))
    phi = np.array([[d.phi11, d.phi12], [d.phi21, d.phi22]])
    chol = np.array([[d.l11, 0.0], [d.l21, d.l22]])
    np.testing.assert_allclose(phi @ phi.T + chol @ chol.T, np.eye(2), rtol=0, atol=1e-14)


@pytest.mark.parametrize("x", [1e-6, 1e-4, 1e-2, 0.024, 0.026, 0.3, 1.0, 3.0])
def test_second_order_discretisation_matches_van_loan(x):
    # ẋ1 = x2, ẋ2 = -x1 - 2 x2 + n, E[n n'] = 4δ (time in units of τ); Van Loan via expm.
    a = np.array([[0.0, 1.0], [-1.0, -2.0]])
    bqb = np.array([[0.0, 0.0], [0.0, 4.0]])
    m = np.zeros((4, 4))
    m[:2, :2] = -a * x
    m[:2, 2:] = bqb * x
    m[2:, 2:] = a.T * x
    e = scipy.linalg.expm(m)
    phi_ref = e[2:, 2:].T
    q_ref = phi_ref @ e[:2, 2:]
    d = second_order_step(x)
    phi = np.array([[d.phi11, d.phi12], [d.phi21, d.phi22]])
    chol = np.array([[d.l11, 0.0], [d.l21, d.l22]])
    np.testing.assert_allclose(phi, phi_ref, rtol=1e-12, atol=1e-14)
    # Compare Q elementwise relative to its own scale: Q11 ~ x³ is tiny for small x.
    q = chol @ chol.T
    np.testing.assert_allclose(q, q_ref, rtol=1e-9, atol=0)


# --- Dryden statistics ----------------------------------------------------------------------

ALT_LOW_M = 3.0  # clamps to 10 ft: L_u = 23.05 m, L_w = 3.048 m, σ_u = 0.98, σ_w = 0.50


@pytest.mark.parametrize(
    ("dt_s", "airspeed_mps", "n", "seed"),
    [
        # Only x = dt V / L enters the discretisation, so a fast airspeed shortens τ and lets a
        # 1 ms run cover many correlation times in a short test.
        (0.001, 50.0, 500_000, 11),
        (0.01, 10.0, 400_000, 12),
        (0.2, 10.0, 40_000, 13),
    ],
)
def test_dryden_std_matches_sigma_at_any_step(dt_s, airspeed_mps, n, seed):
    it = intensities(ALT_LOW_M, W20)
    out = run_dryden(DrydenTurbulence(rng(seed), W20), n, dt_s, ALT_LOW_M, airspeed_mps)
    tau_u, tau_v, tau_w = it.time_constants_s(airspeed_mps)
    for col, sigma, tau, rho in (
        (0, it.sigma_u_mps, tau_u, rho_u),
        (1, it.sigma_v_mps, tau_v, rho_vw),
        (2, it.sigma_w_mps, tau_w, rho_vw),
    ):
        rel_err = std_rel_sampling_error(rho, dt_s / tau, n)
        std = float(np.std(out[:, col]))
        assert abs(std / sigma - 1.0) < 4.0 * rel_err, (col, std, sigma, rel_err)
        assert abs(float(np.mean(out[:, col]))) < 4.0 * sigma * math.sqrt(2 * tau / (n * dt_s))


def test_dryden_autocorrelation_at_one_correlation_length():
    it = intensities(ALT_LOW_M, W20)
    dt_s, lag = 0.05, 10
    v_mps = it.length_u_m / (lag * dt_s)  # so that τ_u = L_u/V is exactly `lag` steps
    n = 200_000
    out = run_dryden(DrydenTurbulence(rng(21), W20), n, dt_s, ALT_LOW_M, v_mps)
    x_u = dt_s * v_mps / it.length_u_m
    r_u = autocorr(out[:, 0], lag)
    assert abs(r_u - math.exp(-1.0)) < 4.0 * bartlett_std(rho_u, x_u, lag, n)
    # Transverse: at lag L/V the correlation is (1 - 1/2) e^{-1}.
    x_v = x_u
    assert abs(autocorr(out[:, 1], lag) - 0.5 / math.e) < 4.0 * bartlett_std(rho_vw, x_v, lag, n)
    x_w = dt_s * v_mps / it.length_w_m
    lag_w = 1
    assert abs(autocorr(out[:, 2], lag_w) - float(rho_vw(np.array(x_w)))) < 4.0 * bartlett_std(
        rho_vw, x_w, lag_w, n
    )


def test_dryden_variance_survives_changing_airspeed_and_altitude():
    # The state is normalised, so per-step changes of τ (V, h) never perturb the variance.
    gen = rng(31)
    n, dt_s = 100_000, 0.05
    alts = gen.uniform(3.0, 10.0, n)
    speeds = gen.uniform(20.0, 40.0, n)
    turb = DrydenTurbulence(rng(32), W20)
    out = np.array([turb.step(dt_s, float(h), float(v)) for h, v in zip(alts, speeds, strict=True)])
    sig_uv = np.array([intensities(float(h), W20).sigma_u_mps for h in alts[::100]])
    norm_u = out[::100, 0] / sig_uv  # thinned: the slow σ lookup would dominate otherwise
    tau_max = intensities(10.0, W20).length_u_m / 20.0
    rel_err = std_rel_sampling_error(rho_u, dt_s / tau_max, n)
    # u at every step against its own σ(h): compare the full series to the mean σ.
    assert abs(np.std(out[:, 0]) / np.mean(sig_uv) - 1.0) < 4.0 * rel_err + 0.02
    assert abs(np.std(norm_u) - 1.0) < 0.06
    assert abs(np.std(out[:, 2]) / 0.5 - 1.0) < 0.03


def test_dryden_floor_on_airspeed():
    a = run_dryden(DrydenTurbulence(rng(5), W20, v_min_mps=2.0), 500, 0.01, 10.0, 0.0)
    b = run_dryden(DrydenTurbulence(rng(5), W20, v_min_mps=2.0), 500, 0.01, 10.0, 2.0)
    np.testing.assert_array_equal(a, b)


def test_dryden_same_seed_same_sequence_different_seed_differs():
    a = run_dryden(DrydenTurbulence(rng(42), W20), 3000, 0.004, 12.0, 6.0)
    b = run_dryden(DrydenTurbulence(rng(42), W20), 3000, 0.004, 12.0, 6.0)
    c = run_dryden(DrydenTurbulence(rng(43), W20), 3000, 0.004, 12.0, 6.0)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_dryden_reset_redraws_state():
    turb = DrydenTurbulence(rng(1), W20)
    first = turb.step(0.01, 10.0, 5.0)
    turb.reset()
    assert turb.step(0.01, 10.0, 5.0) != first


# --- thesis gust, eq. 4.60 ------------------------------------------------------------------


def gust_series(seed: int, dt_s: float, duration_s: float, **kw) -> tuple[np.ndarray, np.ndarray]:
    g = ThesisGust(rng(seed), **kw)
    t = np.arange(round(duration_s / dt_s)) * dt_s
    return t, np.array([g.magnitude_n(float(ti)) for ti in t])


def test_gust_without_noise_is_the_sinusoid():
    g = ThesisGust(rng(0), noise_std_n=0.0, direction_ned=(0.0, 3.0, 4.0))
    for t in (0.0, 0.7, 3.1, 10.0):
        f = g.force_ned_n(t)
        np.testing.assert_allclose(f, 0.5 * math.sin(0.5 * t) * np.array([0.0, 0.6, 0.8]))


def test_gust_mean_amplitude_and_noise_std():
    t, f = gust_series(3, 0.01, 2000.0)  # one physics step per noise sample
    n_noise = len(t)
    assert abs(float(np.mean(f))) < 4 * 0.3 / math.sqrt(n_noise) + 0.5 / (0.5 * 2000.0)
    basis = np.column_stack([np.sin(0.5 * t), np.cos(0.5 * t)])
    coef, *_ = np.linalg.lstsq(basis, f, rcond=None)
    assert coef[0] == pytest.approx(0.5, abs=4 * 0.3 * math.sqrt(2.0 / n_noise))
    assert coef[1] == pytest.approx(0.0, abs=4 * 0.3 * math.sqrt(2.0 / n_noise))
    resid = f - basis @ coef
    assert float(np.std(resid)) == pytest.approx(0.3, rel=4 / math.sqrt(2 * n_noise))
    # White at the noise rate: successive held samples uncorrelated.
    assert abs(autocorr(resid, 1)) < 4 / math.sqrt(n_noise)


def test_gust_noise_is_held_at_its_rate_and_independent_of_dt():
    t_fine, f_fine = gust_series(9, 0.001, 5.0)
    _, f_mid = gust_series(9, 0.01, 5.0)
    _, f_coarse = gust_series(9, 0.03, 5.0)  # skips noise samples between steps
    np.testing.assert_allclose(f_fine[::10], f_mid, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f_fine[::30], f_coarse, rtol=0, atol=1e-12)
    # Zero-order hold: within one 10 ms noise interval only the sinusoid changes.
    noise_fine = f_fine - 0.5 * np.sin(0.5 * t_fine)
    blocks = noise_fine[:5000].reshape(-1, 10)
    np.testing.assert_allclose(blocks, blocks[:, :1].repeat(10, axis=1), atol=1e-12)
    assert len(np.unique(np.round(blocks[:, 0], 12))) == len(blocks)


def test_gust_time_must_not_go_backwards_until_reset():
    g = ThesisGust(rng(0))
    g.magnitude_n(1.0)
    with pytest.raises(ValueError, match="time_s"):
        g.magnitude_n(0.5)
    g.reset()
    g.magnitude_n(0.5)


# --- Wind: conventions and composition -------------------------------------------------------

ORIGIN = np.zeros(3)


@pytest.mark.parametrize(
    ("from_deg", "expected"),
    [
        (0.0, (-5.0, 0.0, 0.0)),  # from north: air moves south
        (90.0, (0.0, -5.0, 0.0)),  # from east: air moves west
        (180.0, (5.0, 0.0, 0.0)),
        (270.0, (0.0, 5.0, 0.0)),
        (45.0, (-5 / math.sqrt(2), -5 / math.sqrt(2), 0.0)),
    ],
)
def test_mean_wind_direction_convention(from_deg, expected):
    s = Wind(5.0, from_deg).sample(0.0, 0.01, np.array([0.0, 0.0, -10.0]), ORIGIN)
    assert isinstance(s, WindSample)
    np.testing.assert_allclose(s.velocity_ned_mps, expected, atol=1e-12)
    np.testing.assert_array_equal(s.force_ned_n, np.zeros(3))


def test_calm_is_zero():
    w = Wind.calm()
    for k in range(5):
        s = w.sample(0.01 * k, 0.01, np.array([1.0, 2.0, -3.0]), np.array([4.0, 5.0, 6.0]))
        np.testing.assert_array_equal(s.velocity_ned_mps, np.zeros(3))
        np.testing.assert_array_equal(s.force_ned_n, np.zeros(3))


class _FixedTurbulence(DrydenTurbulence):
    """Returns a fixed (u, v, w) to check the rotation into NED."""

    def __init__(self, uvw: tuple[float, float, float]) -> None:
        super().__init__(rng(0), W20)
        self.uvw = uvw
        self.calls: list[tuple[float, float, float]] = []

    def step(self, dt_s, alt_m, airspeed_mps):
        self.calls.append((dt_s, alt_m, airspeed_mps))
        return self.uvw


@pytest.mark.parametrize(
    ("uvw", "expected_extra"),
    [
        ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),  # u along the direction of travel (west)
        ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),  # v to the right of it (facing west: north)
        ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0)),  # w positive down
    ],
)
def test_turbulence_axes_rotated_into_ned(uvw, expected_extra):
    turb = _FixedTurbulence(uvw)
    w = Wind(5.0, 90.0, turbulence=turb)
    s = w.sample(0.0, 0.02, np.array([0.0, 0.0, -12.0]), np.array([0.0, -5.0, 3.0]))
    np.testing.assert_allclose(
        s.velocity_ned_mps, np.array([0.0, -5.0, 0.0]) + expected_extra, atol=1e-12
    )
    # Airspeed is measured against the mean air mass; altitude is -down.
    assert turb.calls == [(0.02, 12.0, pytest.approx(3.0))]


def test_wind_with_turbulence_has_sigma_and_zero_mean_in_ned():
    w = Wind.from_config(W20, 90.0, turbulence=True, gust=False, rng=rng(77))
    pos = np.array([0.0, 0.0, -ALT_LOW_M])
    vel = np.array([0.0, -5.0 + 40.0, 0.0])  # 40 m/s relative airspeed: short τ, fast test
    n, dt_s = 60_000, 0.01
    v = np.array([w.sample(k * dt_s, dt_s, pos, vel).velocity_ned_mps for k in range(n)])
    it = intensities(ALT_LOW_M, W20)
    tau_u = it.length_u_m / 40.0
    tol = 4 * std_rel_sampling_error(rho_u, dt_s / tau_u, n)
    assert np.std(v[:, 1]) / it.sigma_u_mps == pytest.approx(1.0, abs=tol)  # u: east-west
    assert np.std(v[:, 0]) / it.sigma_v_mps == pytest.approx(1.0, abs=tol)  # v: north-south
    assert np.std(v[:, 2]) / it.sigma_w_mps == pytest.approx(1.0, abs=tol)
    assert np.mean(v[:, 1]) == pytest.approx(
        -5.0, abs=4 * it.sigma_u_mps * math.sqrt(2 * tau_u / (n * dt_s))
    )


def test_from_config_components_and_streams():
    w = Wind.from_config(5.0, 90.0, turbulence=True, gust=True, rng=rng(3))
    assert isinstance(w.turbulence, DrydenTurbulence) and w.turbulence.w20_mps == 5.0
    assert isinstance(w.gust, ThesisGust)
    np.testing.assert_allclose(w.gust.direction_ned, (0.0, -1.0, 0.0), atol=1e-12)  # downwind
    # Each component has its own child stream: turbulence is the same with or without gust.
    w2 = Wind.from_config(5.0, 90.0, turbulence=True, gust=False, rng=rng(3))
    w3 = Wind.from_config(5.0, 90.0, turbulence=True, gust=True, rng=rng(3))
    w4 = Wind.from_config(5.0, 90.0, turbulence=True, gust=True, rng=rng(4))
    pos, vel = np.array([0.0, 0.0, -8.0]), np.array([1.0, 0.0, 0.0])
    for k in range(200):
        t = 0.005 * k
        a, b = w.sample(t, 0.005, pos, vel), w2.sample(t, 0.005, pos, vel)
        c, d = w3.sample(t, 0.005, pos, vel), w4.sample(t, 0.005, pos, vel)
        np.testing.assert_array_equal(a.velocity_ned_mps, b.velocity_ned_mps)
        np.testing.assert_array_equal(a.force_ned_n, c.force_ned_n)
        np.testing.assert_array_equal(b.force_ned_n, np.zeros(3))
        assert not np.array_equal(a.velocity_ned_mps, d.velocity_ned_mps)
    assert Wind.from_config(5.0, 0.0, turbulence=False, gust=False).turbulence is None


def test_wind_reset_restarts_gust_time():
    w = Wind.from_config(2.0, 0.0, turbulence=True, gust=True, rng=rng(8))
    w.sample(5.0, 0.01, ORIGIN, ORIGIN)
    w.reset()
    w.sample(0.0, 0.01, ORIGIN, ORIGIN)


def test_log_law_shear():
    z0 = 0.15 * FT_M
    w = Wind(5.0, 270.0, shear_z0_m=z0)
    assert w.mean_speed_at_mps(20 * FT_M) == pytest.approx(5.0)
    assert w.mean_speed_at_mps(2.0) == pytest.approx(3.9, abs=0.05)
    assert w.mean_speed_at_mps(10.0) == pytest.approx(5.5, abs=0.05)
    assert w.mean_speed_at_mps(z0 / 2) == 0.0
    s = w.sample(0.0, 0.01, np.array([0.0, 0.0, -10.0]), ORIGIN)
    np.testing.assert_allclose(
        s.velocity_ned_mps, (0.0, w.mean_speed_at_mps(10.0), 0.0), atol=1e-12
    )
    np.testing.assert_allclose(
        w.mean_velocity_ned_mps(2.0), (0.0, w.mean_speed_at_mps(2.0), 0.0), atol=1e-12
    )


# --- bad inputs ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda: Wind(-1.0), r"mean_speed_mps.*-1\.0"),
        (lambda: Wind(math.nan), r"mean_speed_mps.*nan"),
        (lambda: Wind(math.inf), r"mean_speed_mps.*inf"),
        (lambda: Wind(1.0, math.nan), r"from_deg.*nan"),
        (lambda: Wind(1.0, shear_z0_m=0.0), r"shear_z0_m.*0\.0"),
        (lambda: DrydenTurbulence(rng(0), -2.0), r"w20_mps.*-2\.0"),
        (lambda: DrydenTurbulence(rng(0), 5.0, v_min_mps=0.0), r"v_min_mps.*0\.0"),
        (lambda: intensities(math.nan, 5.0), r"alt_m.*nan"),
        (lambda: intensities(5.0, -1.0), r"w20_mps.*-1\.0"),
        (lambda: ThesisGust(rng(0), noise_std_n=-0.3), r"noise_std_n.*-0\.3"),
        (lambda: ThesisGust(rng(0), noise_rate_hz=0.0), r"noise_rate_hz.*0\.0"),
        (lambda: ThesisGust(rng(0), amplitude_n=math.inf), r"amplitude_n.*inf"),
        (lambda: ThesisGust(rng(0), direction_ned=(0.0, 0.0, 0.0)), r"direction_ned"),
        (lambda: ThesisGust(rng(0), direction_ned=(1.0, 0.0)), r"direction_ned"),
        (lambda: second_order_step(0.0), r"x.*0\.0"),
    ],
)
def test_bad_construction_raises_value_error_naming_parameter(make, pattern):
    with pytest.raises(ValueError, match=pattern):
        make()


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"dt_s": 0.0}, r"dt_s.*0\.0"),
        ({"dt_s": -0.01}, r"dt_s.*-0\.01"),
        ({"dt_s": math.nan}, r"dt_s.*nan"),
        ({"dt_s": math.inf}, r"dt_s.*inf"),
        ({"time_s": math.nan}, r"time_s.*nan"),
        ({"pos_ned_m": np.array([0.0, 0.0, math.nan])}, r"pos_ned_m"),
        ({"vel_ned_mps": np.array([math.inf, 0.0, 0.0])}, r"vel_ned_mps"),
    ],
)
def test_bad_sample_arguments_raise_value_error_naming_parameter(kwargs, pattern):
    w = Wind.from_config(5.0, 0.0, turbulence=True, gust=True, rng=rng(0))
    args = {"time_s": 0.0, "dt_s": 0.01, "pos_ned_m": ORIGIN, "vel_ned_mps": ORIGIN} | kwargs
    with pytest.raises(ValueError, match=pattern):
        w.sample(**args)


def test_rng_must_be_a_generator():
    with pytest.raises(TypeError, match="rng"):
        DrydenTurbulence(np.random.RandomState(0), 5.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="rng"):
        Wind.from_config(5.0, 0.0, turbulence=True, gust=False)
