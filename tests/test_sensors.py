"""Tests of the simulated sensors (sitl.sensors): rates, noise statistics, geometry, inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.frames import quat_from_euler
from flightstack.state import VehicleState
from sitl.sensors import (
    DEFAULT_FIELD_NED_GA,
    DEFAULT_HOME,
    Baro,
    BaroNoise,
    Gps,
    GpsNoise,
    Home,
    Imu,
    ImuNoise,
    Magnetometer,
    MagNoise,
    SampleClock,
    SensorSuite,
    earth_field_ned_ga,
    geodetic_to_ned,
    isa_altitude_m,
    isa_pressure_pa,
    isa_temperature_k,
    ned_to_geodetic,
)

G = 9.80665
REST_FORCE = np.array([0.0, 0.0, -G])


def rest() -> VehicleState:
    return VehicleState()


def run_imu(imu: Imu, duration_s: float, step_s: float = 0.001, truth=None, force=REST_FORCE):
    truth = truth if truth is not None else rest()
    out = []
    for k in range(round(duration_s / step_s)):
        s = imu.sample(k * step_s, truth, force)
        if s is not None:
            out.append(s)
    return out


# ------------------------------------------------------------------------------------- clock


def test_clock_rate_right_on_average_with_uneven_steps():
    rng = np.random.default_rng(0)
    clock = SampleClock(250.0)
    t, times = 0.0, []
    while t < 10.0:
        if clock.tick(t) is not None:
            times.append(t)
        t += rng.uniform(0.0002, 0.0018)  # mean 1 ms, jittered
    assert abs(len(times) - 2500) <= 2
    assert np.all(np.diff(times) > 0)


def test_clock_never_two_samples_for_one_instant_and_skips_ahead():
    clock = SampleClock(10.0)
    assert clock.tick(0.0) == 0.0
    assert clock.tick(0.0) is None
    assert clock.tick(0.05) is None
    assert clock.tick(0.1) == pytest.approx(0.1)
    assert clock.tick(0.1) is None
    # A jump over several periods gives one sample, then the grid continues after it.
    assert clock.tick(0.55) == pytest.approx(0.45)
    assert clock.tick(0.58) is None
    assert clock.tick(0.6) is not None
    with pytest.raises(ValueError, match="backwards"):
        clock.tick(0.3)


def test_clock_hits_grid_despite_float_sums():
    clock = SampleClock(10.0)
    t, n = 0.0, 0
    for _ in range(2500):  # 0.004 s summed: 0.1 is never hit exactly
        n += clock.tick(t) is not None
        t += 0.004
    assert n == 100


# --------------------------------------------------------------------------------------- IMU


def test_imu_at_rest_reads_minus_g_within_noise():
    imu = Imu(np.random.default_rng(1), ImuNoise(), rate_hz=250.0)
    samples = run_imu(imu, 4.0, step_s=0.004)
    accel = np.array([s.accel_frd_mps2 for s in samples])
    gyro = np.array([s.gyro_frd_radps for s in samples])
    assert len(samples) == 1000
    sigma_a = ImuNoise().accel_noise_density_mps2_rthz * math.sqrt(250.0)
    # white σ ≈ 0.029 m/s²; the bias after 4 s is ≈ 6e-3·√4 = 0.012 m/s² (1σ)
    assert np.abs(accel.mean(axis=0) - REST_FORCE).max() < 0.05
    assert np.abs(accel - REST_FORCE).max() < 6 * sigma_a + 0.05
    sigma_g = ImuNoise().gyro_noise_density_radps_rthz * math.sqrt(250.0)
    assert np.abs(gyro).max() < 6 * sigma_g + 0.001


def test_plant_specific_force_at_rest_and_tilted_in_free_fall(iris):
    """The accelerometer's input: -g at rest on the ground, nothing in free fall at any attitude."""
    from sitl.plant import Plant

    plant = Plant(iris)
    assert np.allclose(plant.specific_force_frd_mps2, REST_FORCE)
    x = plant.x
    x[2] = -50.0
    x[6:10] = quat_from_euler(0.0, math.radians(90.0), 0.0)
    plant.reset(x)
    assert np.allclose(plant.specific_force_frd_mps2, [0.0, 0.0, 0.0], atol=1e-9)  # falling


@pytest.mark.parametrize("rate_hz", [100.0, 250.0])
def test_imu_white_noise_std_is_density_times_sqrt_rate(rate_hz):
    noise = ImuNoise(gyro_random_walk_radps2_rthz=0.0, accel_random_walk_mps3_rthz=0.0)
    imu = Imu(np.random.default_rng(2), noise, rate_hz=rate_hz)
    samples = run_imu(imu, 4000 / rate_hz, step_s=1.0 / rate_hz)
    accel_err = np.array([s.accel_frd_mps2 for s in samples]) - REST_FORCE
    gyro_err = np.array([s.gyro_frd_radps for s in samples])
    assert accel_err.std() == pytest.approx(
        noise.accel_noise_density_mps2_rthz * math.sqrt(rate_hz), rel=0.03
    )
    assert gyro_err.std() == pytest.approx(
        noise.gyro_noise_density_radps_rthz * math.sqrt(rate_hz), rel=0.03
    )


def test_imu_bias_random_walk_grows_as_sqrt_t():
    sigma_b = 3.8785e-5
    tau = 1000.0
    noise = ImuNoise(gyro_noise_density_radps_rthz=0.0, accel_noise_density_mps2_rthz=0.0)
    root = np.random.default_rng(3)
    biases = {4.0: [], 16.0: []}
    for child in root.spawn(200):
        imu = Imu(child, noise, rate_hz=5.0)  # the bias discretisation is exact at any rate
        for k in range(81):
            t = k * 0.2
            s = imu.sample(t, rest(), REST_FORCE)
            assert s is not None
            if round(t, 6) in biases:
                biases[round(t, 6)].append(s.gyro_frd_radps)
    std = {t: np.array(b).std() for t, b in biases.items()}
    for t, s in std.items():
        expected = sigma_b * math.sqrt(tau / 2 * (1 - math.exp(-2 * t / tau)))  # ≈ σ_b √t
        assert expected == pytest.approx(sigma_b * math.sqrt(t), rel=0.01)
        assert s == pytest.approx(expected, rel=0.12)
    assert std[16.0] / std[4.0] == pytest.approx(2.0, rel=0.15)


def test_imu_uses_truth_rates_and_ideal_preset():
    imu = Imu(np.random.default_rng(4), ImuNoise.ideal())
    truth = VehicleState(omega_frd_radps=np.array([0.1, -0.2, 0.3]))
    s = imu.sample(0.0, truth, np.array([1.0, 2.0, -9.0]))
    assert np.array_equal(s.gyro_frd_radps, [0.1, -0.2, 0.3])
    assert np.array_equal(s.accel_frd_mps2, [1.0, 2.0, -9.0])


def test_imu_turn_on_bias_preset_is_constant_per_run():
    imu = Imu(np.random.default_rng(5), ImuNoise.gazebo_iris())
    samples = run_imu(imu, 1.0, step_s=0.004)
    accel = np.array([s.accel_frd_mps2 for s in samples])
    offset = accel.mean(axis=0) - REST_FORCE
    assert np.abs(offset).max() > 0.02  # 0.196 m/s² σ: visible
    assert np.abs(offset).max() < 1.0


def test_imu_reset_restarts_clock():
    imu = Imu(np.random.default_rng(6))
    assert imu.sample(0.0, rest(), REST_FORCE) is not None
    assert imu.sample(0.001, rest(), REST_FORCE) is None
    imu.reset()
    assert imu.sample(0.001, rest(), REST_FORCE) is not None
    assert np.array_equal(imu.gyro_bias_frd_radps, np.zeros(3))


# --------------------------------------------------------------------------------- geodetic


def test_ned_geodetic_round_trip_within_1mm():
    rng = np.random.default_rng(7)
    for pos in [np.zeros(3), np.array([100.0, -250.0, -120.0]), *rng.uniform(-3000, 3000, (20, 3))]:
        lat, lon, alt = ned_to_geodetic(pos, DEFAULT_HOME)
        back = geodetic_to_ned(lat, lon, alt, DEFAULT_HOME)
        assert np.abs(back - pos).max() < 1e-3


def test_100m_north_is_0_000904_deg_latitude():
    lat, lon, alt = ned_to_geodetic(np.array([100.0, 0.0, 0.0]), DEFAULT_HOME)
    assert lat - DEFAULT_HOME.lat_deg == pytest.approx(0.000904, abs=1e-6)
    assert lon == pytest.approx(DEFAULT_HOME.lon_deg, abs=1e-12)
    assert alt == pytest.approx(DEFAULT_HOME.alt_m, abs=1e-3)  # earth curvature: 0.8 mm
    lat, _, alt = ned_to_geodetic(np.array([0.0, 0.0, -50.0]), DEFAULT_HOME)
    assert alt == pytest.approx(1250.0, abs=1e-6)


# --------------------------------------------------------------------------------------- GPS


@pytest.mark.parametrize("rate_hz", [5.0, 10.0])
def test_gps_fix_rate(rate_hz):
    gps = Gps(np.random.default_rng(8), DEFAULT_HOME, GpsNoise.standard(), rate_hz=rate_hz)
    fixes = [gps.sample(k * 0.004, rest()) for k in range(2500)]  # 10 s at 250 Hz
    fixes = [f for f in fixes if f is not None]
    assert len(fixes) == round(10.0 * rate_hz)
    assert np.allclose(np.diff([f.time_s for f in fixes]), 1.0 / rate_hz, atol=0.0041)


@pytest.mark.parametrize(
    ("noise", "h_std", "v_std", "fix_type"),
    [(GpsNoise.rtk(), 0.02, 0.035, 6), (GpsNoise.standard(), 0.5, 1.0, 3)],
)
def test_gps_error_std(noise, h_std, v_std, fix_type):
    errors = []
    for child in np.random.default_rng(9).spawn(300):
        gps = Gps(child, DEFAULT_HOME, noise, rate_hz=10.0)
        for k in range(10):
            fix = gps.sample(k * 0.1, rest())
            errors.append(geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, DEFAULT_HOME))
    errors = np.array(errors)
    assert errors[:, :2].std() == pytest.approx(h_std, rel=0.1)
    assert errors[:, 2].std() == pytest.approx(v_std, rel=0.1)
    assert np.abs(errors.mean(axis=0)).max() < 0.15 * v_std
    assert fix.eph_m == pytest.approx(h_std)
    assert fix.epv_m == pytest.approx(v_std)
    assert fix.fix_type == fix_type


def test_gps_error_is_correlated_in_time():
    pairs = []
    for child in np.random.default_rng(10).spawn(400):
        gps = Gps(child, DEFAULT_HOME, GpsNoise.standard(), rate_hz=10.0)
        first, second = gps.sample(0.0, rest()), gps.sample(0.1, rest())
        pairs.append(
            [
                geodetic_to_ned(f.lat_deg, f.lon_deg, f.alt_m, DEFAULT_HOME)[0]
                for f in (first, second)
            ]
        )
    lag1 = np.corrcoef(np.array(pairs).T)[0, 1]
    # Gauss–Markov share 0.4²/0.5² = 0.64 with φ = exp(-0.1/60) ≈ 1: lag-1 correlation ≈ 0.64
    assert lag1 == pytest.approx(0.64, abs=0.1)


def test_gps_delay_reports_truth_from_delay_ago():
    delay = 0.2
    gps = Gps(
        np.random.default_rng(11), DEFAULT_HOME, GpsNoise.ideal(), rate_hz=10.0, delay_s=delay
    )
    speed = 2.0
    checked = 0
    for k in range(1000):  # 4 s at 250 Hz, flying north at 2 m/s and climbing at 1 m/s
        t = k * 0.004
        truth = VehicleState(
            pos_ned_m=np.array([speed * t, 0.0, -1.0 * t]),
            vel_ned_mps=np.array([speed, 0.0, -1.0 - 0.5 * t]),
        )
        fix = gps.sample(t, truth)
        if fix is None or t < delay:
            continue
        pos = geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, DEFAULT_HOME)
        assert pos[0] == pytest.approx(speed * (t - delay), abs=1e-3)
        assert pos[2] == pytest.approx(-(t - delay), abs=1e-3)
        assert fix.vel_ned_mps[2] == pytest.approx(-1.0 - 0.5 * (t - delay), abs=1e-9)
        assert fix.time_s == t
        checked += 1
    assert checked >= 35


def test_gps_without_delay_reports_current_truth():
    gps = Gps(np.random.default_rng(12), DEFAULT_HOME, GpsNoise.ideal())
    fix = gps.sample(1.0, VehicleState(pos_ned_m=np.array([10.0, 20.0, -30.0])))
    pos = geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, DEFAULT_HOME)
    assert np.allclose(pos, [10.0, 20.0, -30.0], atol=1e-6)
    assert fix.alt_m == pytest.approx(1230.0, abs=1e-3)


# -------------------------------------------------------------------------------------- baro


def test_isa_pressure_values():
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=2.0)
    assert isa_temperature_k(1000.0) == pytest.approx(281.65)
    for alt in (-100.0, 0.0, 1200.0, 5000.0):
        assert isa_altitude_m(isa_pressure_pa(alt)) == pytest.approx(alt, abs=1e-6)


def test_baro_ideal_reads_isa_at_home_altitude():
    baro = Baro(np.random.default_rng(13), Home(0.0, 0.0, 0.0), noise=BaroNoise.ideal())
    s = baro.sample(0.0, rest())
    assert s.pressure_pa == pytest.approx(101325.0)
    assert s.temperature_c == pytest.approx(15.0)
    baro = Baro(np.random.default_rng(13), DEFAULT_HOME, noise=BaroNoise.ideal())
    s = baro.sample(0.0, VehicleState(pos_ned_m=np.array([0.0, 0.0, 200.0])))  # 200 m below
    assert s.pressure_pa == pytest.approx(89874.6, abs=2.0)
    assert s.pressure_alt_m == pytest.approx(1000.0, abs=1e-6)


def test_baro_altitude_noise_and_rate():
    noise = BaroNoise(pressure_std_pa=1.0, drift_std_pa=0.0)
    baro = Baro(np.random.default_rng(14), DEFAULT_HOME, rate_hz=50.0, noise=noise)
    samples = [baro.sample(k * 0.004, rest()) for k in range(25000)]  # 100 s
    samples = [s for s in samples if s is not None]
    assert len(samples) == 5000
    alt = np.array([s.pressure_alt_m for s in samples])
    p = isa_pressure_pa(DEFAULT_HOME.alt_m)
    dalt_dp = (isa_altitude_m(p + 0.5) - isa_altitude_m(p - 0.5)) / 1.0  # ≈ -0.095 m/Pa
    assert alt.std() == pytest.approx(abs(dalt_dp) * 1.0, rel=0.05)
    assert alt.mean() == pytest.approx(DEFAULT_HOME.alt_m, abs=0.01)


def test_baro_drift_is_slow():
    baro = Baro(np.random.default_rng(15), DEFAULT_HOME, rate_hz=50.0, noise=BaroNoise())
    for k in range(3001):  # 60 s
        baro.sample(k * 0.02, rest())
    # stationary 5 Pa, τ 600 s: after 60 s, σ ≈ 5·√(1 - e^-0.2) ≈ 2.1 Pa
    assert 0.0 < abs(baro.drift_pa) < 10.0


# --------------------------------------------------------------------------------------- mag


def test_mag_field_comes_from_the_world_magnetic_model():
    field = earth_field_ned_ga()
    assert np.allclose(field, DEFAULT_FIELD_NED_GA, rtol=0.02)
    assert np.linalg.norm(field) == pytest.approx(0.363, abs=0.01)
    # Zurich: about 48 µT, dipping ~63° (WMM-2025), far from the equatorial default home.
    zurich = earth_field_ned_ga(Home(47.4, 8.5, 488.0), 2026.5)
    assert np.linalg.norm(zurich) == pytest.approx(0.48, abs=0.01)
    assert math.degrees(math.atan2(zurich[2], math.hypot(*zurich[:2]))) == pytest.approx(
        63, abs=1.5
    )


def test_mag_reads_field_rotated_into_body():
    b = np.array([0.36, 0.01, 0.04])
    mag = Magnetometer(np.random.default_rng(16), b, noise=MagNoise.ideal())
    s = mag.sample(0.0, rest())
    assert np.allclose(s.field_frd_ga, b)
    # Yaw +90°: nose east, right wing south. Forward reads B_east, right reads -B_north.
    yawed = VehicleState(q_frd_to_ned=quat_from_euler(0.0, 0.0, math.pi / 2))
    s = mag.sample(0.01, yawed)
    assert np.allclose(s.field_frd_ga, [b[1], -b[0], b[2]], atol=1e-12)


def test_mag_noise_std_and_hard_iron():
    noise = MagNoise(bias_random_walk_ga_rthz_per_s=0.0, hard_iron_frd_ga=(0.05, 0.0, -0.02))
    mag = Magnetometer(np.random.default_rng(17), DEFAULT_FIELD_NED_GA, rate_hz=100.0, noise=noise)
    readings = np.array([mag.sample(k * 0.01, rest()).field_frd_ga for k in range(3000)])
    err = readings - DEFAULT_FIELD_NED_GA
    assert err.mean(axis=0) == pytest.approx([0.05, 0.0, -0.02], abs=5e-4)
    assert (err - err.mean(axis=0)).std() == pytest.approx(0.4e-3 * 10.0, rel=0.05)


# ------------------------------------------------------------------------------ suite, seeds


def _run_suite(seed: int):
    suite = SensorSuite(np.random.default_rng(seed), gps_delay_s=0.11)
    out = []
    for k in range(500):
        t = k * 0.004
        truth = VehicleState(pos_ned_m=np.array([t, 0.5 * t, -2.0 * t]))
        out.append(suite.sample(t, truth, REST_FORCE))
    return out


def _flatten(readings) -> np.ndarray:
    values = []
    for r in readings:
        if r.imu is not None:
            values += [*r.imu.accel_frd_mps2, *r.imu.gyro_frd_radps]
        if r.gps is not None:
            values += [r.gps.lat_deg, r.gps.lon_deg, r.gps.alt_m, *r.gps.vel_ned_mps]
        if r.baro is not None:
            values += [r.baro.pressure_pa, r.baro.pressure_alt_m]
        if r.mag is not None:
            values += list(r.mag.field_frd_ga)
    return np.array(values)


def test_same_seed_same_samples():
    a, b, c = _flatten(_run_suite(42)), _flatten(_run_suite(42)), _flatten(_run_suite(43))
    assert np.array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)


def test_suite_rates_and_reset():
    readings = _run_suite(1)  # 2 s at 250 Hz
    counts = [
        sum(getattr(r, name) is not None for r in readings)
        for name in ("imu", "gps", "baro", "mag")
    ]
    assert counts == [500, 20, 100, 200]
    suite = SensorSuite(np.random.default_rng(1))
    first = suite.sample(0.0, rest(), REST_FORCE)
    assert None not in (first.imu, first.gps, first.baro, first.mag)
    assert suite.sample(0.0, rest(), REST_FORCE).imu is None
    suite.reset()
    assert suite.sample(0.0, rest(), REST_FORCE).gps is not None


# ------------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize("rate", [0.0, -5.0, math.nan, math.inf])
def test_bad_rates_raise(rate):
    rng = np.random.default_rng(0)
    for make in (
        lambda: Imu(rng, rate_hz=rate),
        lambda: Gps(rng, rate_hz=rate),
        lambda: Baro(rng, rate_hz=rate),
        lambda: Magnetometer(rng, DEFAULT_FIELD_NED_GA, rate_hz=rate),
    ):
        with pytest.raises(ValueError, match="rate_hz"):
            make()


def test_bad_noise_and_config_raise():
    with pytest.raises(ValueError, match="accel_noise_density_mps2_rthz"):
        ImuNoise(accel_noise_density_mps2_rthz=-1.0)
    with pytest.raises(ValueError, match="gyro_bias_correlation_time_s"):
        ImuNoise(gyro_bias_correlation_time_s=0.0)
    with pytest.raises(ValueError, match="horizontal_white_std_m"):
        GpsNoise(-0.1, 0.0, 0.0, 0.0, 60.0, 0.1, 0.1, 3, 10)
    with pytest.raises(ValueError, match="fix_type"):
        GpsNoise(0.1, 0.0, 0.0, 0.0, 60.0, 0.1, 0.1, 3.5, 10)
    with pytest.raises(ValueError, match="pressure_std_pa"):
        BaroNoise(pressure_std_pa=math.nan)
    with pytest.raises(ValueError, match="noise_density_ga_rthz"):
        MagNoise(noise_density_ga_rthz=-1e-3)
    with pytest.raises(ValueError, match="delay_s"):
        Gps(np.random.default_rng(0), delay_s=-0.1)
    with pytest.raises(ValueError, match="field_ned_ga"):
        Magnetometer(np.random.default_rng(0), np.array([0.3, math.nan, 0.0]))


def test_bad_geodetic_inputs_raise():
    with pytest.raises(ValueError, match="lat_deg"):
        Home(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="lon_deg"):
        Home(0.0, 200.0, 0.0)
    with pytest.raises(ValueError, match="alt_m"):
        Home(0.0, 0.0, math.inf)
    with pytest.raises(ValueError, match="lat_deg"):
        geodetic_to_ned(-90.5, 0.0, 0.0, DEFAULT_HOME)
    with pytest.raises(ValueError, match="pos_ned_m"):
        ned_to_geodetic(np.array([0.0, math.nan, 0.0]), DEFAULT_HOME)
    with pytest.raises(ValueError, match="alt_m"):
        isa_pressure_pa(20000.0)
    with pytest.raises(ValueError, match="pressure_pa"):
        isa_altitude_m(-1.0)


def test_bad_sample_inputs_raise():
    imu = Imu(np.random.default_rng(0))
    with pytest.raises(ValueError, match="time_s"):
        imu.sample(math.nan, rest(), REST_FORCE)
    with pytest.raises(ValueError, match="specific_force_frd_mps2"):
        imu.sample(0.0, rest(), np.array([0.0, math.inf, 0.0]))
    gps = Gps(np.random.default_rng(0))
    with pytest.raises(ValueError, match="pos_ned_m"):
        gps.sample(0.0, VehicleState(pos_ned_m=np.array([math.nan, 0.0, 0.0])))
    baro = Baro(np.random.default_rng(0))
    baro.sample(1.0, rest())
    with pytest.raises(ValueError, match="backwards"):
        baro.sample(0.5, rest())
    mag = Magnetometer(np.random.default_rng(0), DEFAULT_FIELD_NED_GA)
    with pytest.raises(ValueError, match="q_frd_to_ned"):
        mag.sample(0.0, VehicleState(q_frd_to_ned=np.array([math.nan, 0.0, 0.0, 0.0])))


def test_normal_stream_hands_out_the_generators_numbers_in_order():
    from sitl.sensors.normals import NormalStream

    sizes = np.random.default_rng(30).integers(0, 4, 3000)
    stream, plain = NormalStream(np.random.default_rng(31), block=64), np.random.default_rng(31)
    for size in sizes:
        if size == 0:
            assert stream.standard_normal() == plain.standard_normal()
        else:
            np.testing.assert_array_equal(stream.standard_normal(int(size)),
                                          plain.standard_normal(int(size)))  # fmt: skip


def test_suite_readings_are_those_of_unbuffered_generators():
    """Drawing a block ahead changes no reading: a seeded run replays exactly."""
    from flightstack.state import VehicleState

    buffered = SensorSuite(np.random.default_rng(32), gps_delay_s=0.11)
    plain = SensorSuite(np.random.default_rng(32), gps_delay_s=0.11)
    for sensor in (plain.gps, plain.baro, plain.mag):
        sensor._rng = sensor._rng.rng
    plain.imu._gyro._rng = plain.imu._accel._rng = plain.imu._gyro._rng.rng
    rng = np.random.default_rng(33)
    for k in range(1500):
        truth = VehicleState(rng.normal(size=3), rng.normal(size=3),
                             np.array([1.0, 0.0, 0.0, 0.0]), rng.normal(size=3))  # fmt: skip
        sums = rng.normal(size=6)
        a = buffered.sample_cycle(k * 0.004, truth, sums, 4)
        b = plain.sample_cycle(k * 0.004, truth, sums, 4)
        for x, y in zip((a.imu, a.gps, a.baro, a.mag), (b.imu, b.gps, b.baro, b.mag), strict=True):
            assert (x is None) == (y is None)
            if x is not None:
                for name, value in vars(x).items():
                    np.testing.assert_array_equal(value, getattr(y, name))
