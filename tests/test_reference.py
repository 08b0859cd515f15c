"""Reference trajectories: analytic derivatives agree with finite differences; limits hold."""

import math

import numpy as np
import pytest

from flightstack.reference import BowTie, Helix, MinimumJerkPath, Sequenced, Step

REFERENCES = {
    "helix": Helix((0, 0, -5), radius_m=3, period_s=20, climb_rate_mps=0.2, start_s=1.0),
    "bowtie": BowTie((0, 0, -5), half_length_m=4, half_width_m=2, period_s=24, start_s=1.0),
    "min_jerk": MinimumJerkPath(
        [(0, 0, -2), (5, 0, -2), (5, 5, -4), (0, 0, -2)], yaws_rad=[0, 1.0, -2.5, 3.0], hold_s=1.0
    ),
}


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_derivatives_match_finite_differences(name):
    ref = REFERENCES[name]
    h = 1e-5
    for t in np.linspace(1.5, 14.0, 23):
        before, now, after = ref(t - h), ref(t), ref(t + h)
        assert np.allclose(
            (after.pos_ned_m - before.pos_ned_m) / (2 * h), now.vel_ned_mps, atol=1e-5
        )
        assert np.allclose(
            (after.vel_ned_mps - before.vel_ned_mps) / (2 * h), now.acc_ned_mps2, atol=1e-4
        )
        assert np.allclose(
            (after.acc_ned_mps2 - before.acc_ned_mps2) / (2 * h), now.jerk_ned_mps3, atol=1e-3
        )
        yaw_rate = math.remainder(after.yaw_rad - before.yaw_rad, 2 * math.pi) / (2 * h)
        assert yaw_rate == pytest.approx(now.yaw_rate_radps, abs=1e-4)


def test_helix_and_bowtie_shapes():
    helix = REFERENCES["helix"]
    radii = [np.linalg.norm(helix(t).pos_ned_m[:2]) for t in np.linspace(1, 30, 50)]
    assert np.allclose(radii, 3.0)
    assert helix(11.0).pos_ned_m[2] == pytest.approx(-5 - 0.2 * 10.0)
    bowtie = REFERENCES["bowtie"]
    path = np.array([bowtie(t).pos_ned_m for t in np.linspace(1, 25, 400)])
    assert path[:, 0].max() == pytest.approx(4, abs=1e-3) and path[:, 1].max() == pytest.approx(
        1, abs=1e-2
    )
    assert np.allclose(
        bowtie(1.0).pos_ned_m, bowtie(13.0).pos_ned_m, atol=1e-9
    )  # crosses the centre


def test_minimum_jerk_respects_limits_and_stops_at_waypoints():
    path = MinimumJerkPath(
        [(0, 0, 0), (10, 0, 0), (10, 4, -3)], max_speed_mps=2.0, max_acc_mps2=1.0
    )
    times = np.linspace(-1, path.duration_s + 1, 4000)
    setpoints = [path(t) for t in times]
    speeds = [np.linalg.norm(s.vel_ned_mps) for s in setpoints]
    accs = [np.linalg.norm(s.acc_ned_mps2) for s in setpoints]
    assert max(speeds) <= 2.0 + 1e-9 and max(accs) <= 1.0 + 1e-6
    assert max(speeds) > 1.9  # the long leg is speed-limited, not slower than it need be
    assert np.allclose(path(path.duration_s + 5).pos_ned_m, [10, 4, -3])
    knot = 15 / 8 * 10 / 2.0
    assert np.allclose(path(knot).pos_ned_m, [10, 0, 0]) and np.allclose(path(knot).vel_ned_mps, 0)


def test_step_and_sequence():
    step = Step((0, 0, -1), (1, 0, -1), step_s=2.0)
    assert step(1.99).pos_ned_m[0] == 0 and step(2.0).pos_ned_m[0] == 1
    seq = Sequenced([0.0, 5.0], [step, REFERENCES["helix"]])
    assert seq(4.0).pos_ned_m[0] == 1 and np.allclose(
        seq(6.0).pos_ned_m, REFERENCES["helix"](6.0).pos_ned_m
    )


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Helix((0, 0, 0), radius_m=0), "radius_m must be finite and > 0"),
        (lambda: BowTie((0, 0, 0), period_s=math.nan), "period_s must be finite"),
        (lambda: MinimumJerkPath([(0, 0, 0)]), "at least two waypoints"),
        (lambda: MinimumJerkPath([(0, 0, 0), (1, math.inf, 0)]), "must be finite"),
        (lambda: MinimumJerkPath([(0, 0, 0), (1, 0, 0)], yaws_rad=[0.0]), "one yaw per waypoint"),
        (lambda: Sequenced([1.0, 1.0], [Step((0, 0, 0), (0, 0, 0), 0)] * 2), "must increase"),
    ],
)
def test_bad_references_are_refused(build, message):
    with pytest.raises(ValueError, match=message):
        build()
