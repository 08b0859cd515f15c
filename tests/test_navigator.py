"""The navigator: smooth setpoints, PX4's mission item reaching, camera triggers, RTL, and a
closed-loop mission with the real plant and controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.controllers.catalog import build_controller
from flightstack.frames import quat_from_euler
from flightstack.geodetic import DEFAULT_HOME, ned_to_geodetic
from flightstack.state import VehicleState
from sitl.plant import Plant
from sitl.vehicle import mission_items as mi
from sitl.vehicle.navigator import (
    CameraTrigger,
    CurrentChanged,
    ItemReached,
    ItemSkipped,
    Landed,
    MissionFinished,
    ModeChanged,
    Navigator,
    NavigatorConfig,
    NavMode,
    RtlPhase,
)

HOME = DEFAULT_HOME
DT = 0.004  # 250 Hz, the controller rate


def item(seq, command, n=0.0, e=0.0, alt=10.0, p1=0.0, p2=0.0, p3=0.0, p4=math.nan, frame=None):
    """A mission item at NED (n, e) and ``alt`` m above home (relative frame)."""
    if command in (mi.NAV_WAYPOINT, mi.NAV_TAKEOFF, mi.NAV_LAND, mi.NAV_LOITER_TIME):
        lat, lon, _ = ned_to_geodetic(np.array([n, e, -alt if math.isfinite(alt) else 0.0]), HOME)
        x, y = round(lat * 1e7), round(lon * 1e7)
        frame = mi.FRAME_GLOBAL_RELATIVE_ALT_INT if frame is None else frame
    else:
        x = y = 0
        frame = mi.FRAME_MISSION if frame is None else frame
    return mi.MissionItem(seq, frame, command, 0, 1, p1, p2, p3, p4, x, y, alt)


def mission(*specs):
    return tuple(item(i, *spec[:1], **spec[1]) for i, spec in enumerate(specs))


def at_rest(n=0.0, e=0.0, d=0.0, yaw=0.0):
    return VehicleState(
        np.array([n, e, d], float), np.zeros(3), quat_from_euler(0.0, 0.0, yaw), np.zeros(3)
    )


def tracking(setpoint, offset=(0.0, 0.0, 0.0)):
    """A scripted estimate: the vehicle is where the setpoint is (plus ``offset``), never
    below the ground."""
    pos = setpoint.pos_ned_m + np.asarray(offset, float)
    vel = setpoint.vel_ned_mps.copy()
    if pos[2] > 0.0:
        pos[2], vel[2] = 0.0, 0.0
    return VehicleState(pos, vel, quat_from_euler(0.0, 0.0, setpoint.yaw_rad), np.zeros(3))


class Flight:
    """Run a navigator against a scripted estimate and keep what it did."""

    def __init__(self, nav: Navigator, estimate: VehicleState, time_s: float = 0.0):
        self.nav = nav
        self.estimate = estimate
        self.time_s = time_s
        self.times: list[float] = []
        self.setpoints = []
        self.estimates: list[VehicleState] = []
        self.events: list = []
        self.phases: list = []

    def run(self, duration_s, script=tracking, until=None):
        end = self.time_s + duration_s
        while self.time_s < end:
            sp = self.nav.update(self.time_s, self.estimate)
            self.times.append(self.time_s)
            self.setpoints.append(sp)
            self.estimates.append(self.estimate)
            self.events += [(self.time_s, e) for e in self.nav.pop_events()]
            if self.nav.rtl_phase is not None and (
                not self.phases or self.phases[-1] != self.nav.rtl_phase
            ):
                self.phases.append(self.nav.rtl_phase)
            self.estimate = script(sp)
            self.time_s += DT
            if until is not None and until(self):
                break
        return self

    def of(self, kind):
        return [e for _, e in self.events if isinstance(e, kind)]

    def when(self, predicate):
        return next(t for t, e in self.events if predicate(e))

    @property
    def pos(self):
        return np.array([s.pos_ned_m for s in self.setpoints])

    @property
    def vel(self):
        return np.array([s.vel_ned_mps for s in self.setpoints])

    @property
    def acc(self):
        return np.array([s.acc_ned_mps2 for s in self.setpoints])


def landed(flight):
    return flight.nav.wants_disarm


def assert_smooth(flight, v_h=5.0, v_up=3.0, v_down=1.5, acc=4.0, tol=1e-6):
    """Bounded speed and acceleration, and position/velocity continuous and consistent."""
    pos, vel, accel = flight.pos, flight.vel, flight.acc
    assert np.isfinite(pos).all() and np.isfinite(vel).all() and np.isfinite(accel).all()
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= v_h + tol
    assert -vel[:, 2].min() <= v_up + tol
    assert vel[:, 2].max() <= v_down + tol
    assert np.linalg.norm(accel, axis=1).max() <= acc * 1.05
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert step.max() <= max(v_h, v_up, v_down) * DT * 1.01 + tol  # no position jumps
    dv = np.linalg.norm(np.diff(vel, axis=0), axis=1)
    assert dv.max() <= acc * 1.05 * DT + tol  # no velocity jumps
    # the velocity is the position's derivative (trapezoid rule)
    predicted = pos[:-1] + 0.5 * (vel[:-1] + vel[1:]) * DT
    assert np.abs(predicted - pos[1:]).max() < 2e-3


# --- configuration ----------------------------------------------------------------------------


def test_config_has_px4_multicopter_defaults_and_reads_params():
    config = NavigatorConfig()
    params = config.as_params()
    assert params["MIS_TAKEOFF_ALT"] == 2.5 and params["MPC_TKO_SPEED"] == 1.5
    assert params["MPC_LAND_SPEED"] == 0.7 and params["MPC_XY_CRUISE"] == 5.0
    assert params["NAV_ACC_RAD"] == 2.0 and params["NAV_MC_ALT_RAD"] == 0.8
    assert params["RTL_RETURN_ALT"] == 30.0 and params["RTL_DESCEND_ALT"] == 10.0
    assert params["RTL_CONE_ANG"] == 45.0 and params["RTL_LAND_DELAY"] == 0.0
    assert NavigatorConfig.from_params(params) == config
    tuned = NavigatorConfig.from_params(
        {
            "MPC_XY_CRUISE": 8.0,
            "RTL_RETURN_ALT": 50,
            "NAV_ACC_RAD": math.nan,
            "FOO": 1.0,
            "MPC_LAND_SPEED": 99.0,
            "MPC_TKO_SPEED": "fast",
        }
    )
    assert tuned.cruise_speed_mps == 8.0 and tuned.rtl_return_alt_m == 50.0
    assert tuned.acceptance_radius_m == 2.0  # NaN keeps the default
    assert tuned.land_speed_mps == 0.7  # out of range keeps the default
    assert tuned.takeoff_speed_mps == 1.5
    assert NavigatorConfig(cruise_speed_mps=math.inf).cruise_speed_mps == 5.0


# --- smooth trajectories ----------------------------------------------------------------------


def test_takeoff_climbs_smoothly_at_the_takeoff_speed_then_holds():
    nav = Navigator(NavigatorConfig(), HOME)
    nav.takeoff(0.0, at_rest(), altitude_m=10.0)
    flight = Flight(nav, at_rest()).run(12.0)
    assert_smooth(flight, v_h=0.0, v_up=1.5)
    assert -flight.vel[:, 2].min() == pytest.approx(1.5, abs=1e-6)  # climbs at MPC_TKO_SPEED
    assert flight.pos[-1] == pytest.approx([0.0, 0.0, -10.0])
    assert nav.mode is NavMode.LOITER
    assert [e.mode for e in flight.of(ModeChanged)] == [NavMode.LOITER]


def test_takeoff_goes_at_least_to_mis_takeoff_alt():
    nav = Navigator(NavigatorConfig(), HOME)
    nav.takeoff(0.0, at_rest(), altitude_m=0.5)
    flight = Flight(nav, at_rest()).run(6.0)
    assert flight.pos[-1][2] == pytest.approx(-2.5)


def test_waypoint_legs_are_smooth_and_fly_at_cruise_speed():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_TAKEOFF, {"alt": 10.0}),
        (mi.NAV_WAYPOINT, {"n": 60.0, "alt": 10.0}),
        (mi.NAV_WAYPOINT, {"n": 60.0, "e": 40.0, "alt": 14.0}),
        (mi.NAV_WAYPOINT, {"n": 0.0, "e": 0.0, "alt": 10.0}),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(90.0, until=lambda f: f.nav.mission_finished)
    assert flight.of(MissionFinished)
    assert_smooth(flight)
    assert np.hypot(flight.vel[:, 0], flight.vel[:, 1]).max() == pytest.approx(5.0, abs=1e-6)
    yaw_rates = np.array([s.yaw_rate_radps for s in flight.setpoints])
    assert np.abs(yaw_rates).max() <= math.radians(60.0) * 1.05  # MPC_YAWRAUTO_MAX
    # turns to face the waypoint on each leg (MPC_YAW_MODE 0): the east leg ends heading +90°
    east_leg = [s.yaw_rad for s in flight.setpoints if s.vel_ned_mps[1] > 0.1]
    assert east_leg[-1] == pytest.approx(math.pi / 2, abs=1e-3)  # bearing via lat/lon 1e-7°
    assert min(east_leg) >= 0.0 and max(east_leg) <= math.pi / 2 + 1e-3


def test_landing_descends_smoothly_with_the_px4_speed_profile_and_asks_to_disarm():
    nav = Navigator(NavigatorConfig(), HOME)
    start = at_rest(3.0, 4.0, -15.0)
    nav.land(0.0, start)
    flight = Flight(nav, start).run(40.0, until=landed)
    assert_smooth(flight, v_h=0.0)
    vz, heights = flight.vel[:, 2], -flight.pos[:, 2]
    assert vz[heights > 10.5].max() == pytest.approx(1.5, abs=1e-3)  # MPC_Z_V_AUTO_DN
    assert vz[(heights < 4.5) & (heights > 0.2)].max() == pytest.approx(0.7, abs=1e-3)
    assert np.allclose(flight.pos[:, :2], [3.0, 4.0])  # straight down where it was
    (touchdown,) = flight.of(Landed)
    assert touchdown.pos_ned_m[2] == 0.0
    assert nav.wants_disarm and nav.landed


def test_a_new_command_while_moving_brakes_smoothly():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission((mi.NAV_TAKEOFF, {"alt": 10.0}), (mi.NAV_WAYPOINT, {"n": 100.0}))
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(14.0)
    assert flight.vel[-1][0] > 4.0  # cruising north
    nav.loiter(flight.time_s, flight.estimate)
    flight.run(6.0)
    assert_smooth(flight)
    assert np.linalg.norm(flight.vel[-1]) == 0.0
    nav.land(flight.time_s, flight.estimate)
    flight.run(30.0, until=landed)
    assert_smooth(flight)
    assert flight.of(Landed)


# --- mission item reaching (mission_block.cpp is_mission_item_reached) -----------------------


def test_events_follow_px4_order():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_TAKEOFF, {"alt": 5.0}),
        (mi.DO_CHANGE_SPEED, {"p1": 1.0, "p2": 3.0, "p3": -1.0}),
        (mi.NAV_WAYPOINT, {"n": 10.0, "alt": 5.0}),
        (mi.NAV_LAND, {"n": 10.0, "alt": 0.0}),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(60.0, until=landed)
    kinds = [
        (type(e).__name__, getattr(e, "seq", None))
        for _, e in flight.events
        if isinstance(e, CurrentChanged | ItemReached | MissionFinished | Landed)
    ]
    assert kinds == [
        ("CurrentChanged", 0), ("ItemReached", 0),
        ("CurrentChanged", 1), ("ItemReached", 1),
        ("CurrentChanged", 2), ("ItemReached", 2),
        ("CurrentChanged", 3), ("Landed", None), ("ItemReached", 3),
        ("MissionFinished", None),
    ]  # fmt: skip
    assert nav.mission_current == 3


def hover_estimate(n, e, d):
    """A vehicle parked at (n, e, d) whatever it is told."""
    return lambda setpoint: at_rest(n, e, d)


def test_waypoint_is_reached_inside_its_acceptance_radius_only():
    # The vehicle stays 1.5 m short of the waypoint (10, 0, -5).
    items = mission((mi.NAV_WAYPOINT, {"n": 10.0, "alt": 5.0}), (mi.NAV_WAYPOINT, {"n": 20.0}))
    for radius, reached in ((0.0, True), (2.5, True), (1.0, False)):  # 0: NAV_ACC_RAD 2 m
        nav = Navigator(NavigatorConfig(), HOME)
        leg = (replace_param(items[0], param2=radius), *items[1:])
        start = at_rest(8.5, 0.0, -5.0)
        nav.start_mission(0.0, start, leg)
        flight = Flight(nav, start).run(15.0, script=hover_estimate(8.5, 0.0, -5.0))
        assert bool(flight.of(ItemReached)) is reached, radius
    # altitude acceptance NAV_MC_ALT_RAD 0.8 m: 1 m too low is not there
    nav = Navigator(NavigatorConfig(), HOME)
    nav.start_mission(0.0, at_rest(10.0, 0.0, -4.0), items)
    flight = Flight(nav, at_rest(10.0, 0.0, -4.0)).run(15.0, script=hover_estimate(10, 0, -4))
    assert not flight.of(ItemReached)


def replace_param(it, **changes):
    from dataclasses import replace

    return replace(it, **changes)


def test_waypoint_hold_time_starts_when_the_position_is_reached():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_WAYPOINT, {"n": 20.0, "alt": 5.0, "p1": 4.0}),
        (mi.NAV_WAYPOINT, {"n": 30.0, "alt": 5.0}),
    )
    start = at_rest(0.0, 0.0, -5.0)
    nav.start_mission(0.0, start, items)
    flight = Flight(nav, start).run(40.0, until=lambda f: len(f.of(ItemReached)) >= 1)
    t_reached = flight.when(lambda e: isinstance(e, ItemReached) and e.seq == 0)
    inside = [
        t for t, s in zip(flight.times, flight.estimates, strict=True)
        if math.hypot(s.pos_ned_m[0] - 20.0, s.pos_ned_m[1]) <= 2.0
    ]  # fmt: skip
    assert t_reached - inside[0] == pytest.approx(4.0, abs=2 * DT)
    assert flight.pos[-1] == pytest.approx([20.0, 0.0, -5.0], abs=0.02)  # held at the waypoint


def test_waypoint_with_yaw_waits_for_the_heading():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_WAYPOINT, {"n": 5.0, "alt": 5.0, "p4": 90.0}),
    )
    start = at_rest(5.0, 0.0, -5.0)
    nav.start_mission(0.0, start, items)
    # the vehicle does not turn: never reached
    flight = Flight(nav, start).run(10.0, script=hover_estimate(5.0, 0.0, -5.0))
    assert not flight.of(ItemReached)
    assert flight.setpoints[-1].yaw_rad == pytest.approx(math.pi / 2)
    # a vehicle that follows the heading reaches it once within MIS_YAW_ERR
    nav = Navigator(NavigatorConfig(), HOME)
    nav.start_mission(0.0, start, items)
    flight = Flight(nav, start).run(10.0)
    t = flight.when(lambda e: isinstance(e, ItemReached))
    yaw_then = flight.setpoints[flight.times.index(t) - 1].yaw_rad
    assert abs(yaw_then - math.pi / 2) < math.radians(12.0)


def test_loiter_time_waits_its_seconds_at_the_point():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_TAKEOFF, {"alt": 5.0}),
        (mi.NAV_LOITER_TIME, {"n": 10.0, "alt": 5.0, "p1": 6.0}),
        (mi.NAV_WAYPOINT, {"n": 20.0, "alt": 5.0}),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(60.0, until=lambda f: f.nav.mission_current == 2)
    t_done = flight.when(lambda e: isinstance(e, ItemReached) and e.seq == 1)
    t_in = next(
        t for t, s in zip(flight.times, flight.estimates, strict=True)
        if t > 1.0 and math.hypot(s.pos_ned_m[0] - 10.0, s.pos_ned_m[1]) <= 2.0
    )  # fmt: skip
    assert t_done - t_in == pytest.approx(6.0, abs=2 * DT)
    still = [
        s for t, s in zip(flight.times, flight.setpoints, strict=True) if t_done - 3 < t < t_done
    ]
    assert all(np.allclose(s.pos_ned_m, still[0].pos_ned_m) for s in still)
    assert still[0].pos_ned_m == pytest.approx([10.0, 0.0, -5.0], abs=0.02)


def test_do_change_speed_changes_the_leg_speed():
    def peak_speed(*extra):
        nav = Navigator(NavigatorConfig(), HOME)
        items = mission(*extra, (mi.NAV_WAYPOINT, {"n": 80.0, "alt": 5.0}))
        start = at_rest(0.0, 0.0, -5.0)
        nav.start_mission(0.0, start, items)
        flight = Flight(nav, start).run(80.0, until=lambda f: f.nav.mission_finished)
        assert_smooth(flight, v_h=12.0)
        return np.hypot(flight.vel[:, 0], flight.vel[:, 1]).max()

    assert peak_speed() == pytest.approx(5.0)
    slower = (mi.DO_CHANGE_SPEED, {"p1": 1.0, "p2": 2.0, "p3": -1.0})
    assert peak_speed(slower) == pytest.approx(2.0)
    assert peak_speed((mi.DO_CHANGE_SPEED, {"p1": 1.0, "p2": 8.0})) == pytest.approx(8.0)
    assert peak_speed((mi.DO_CHANGE_SPEED, {"p1": 1.0, "p2": -1.0})) == pytest.approx(5.0)
    assert peak_speed((mi.DO_CHANGE_SPEED, {"p1": 1.0, "p2": math.nan})) == pytest.approx(5.0)


# --- camera -----------------------------------------------------------------------------------


def test_camera_triggers_every_trigger_distance_along_a_leg():
    nav = Navigator(NavigatorConfig(), HOME)
    length, spacing = 100.0, 7.0
    items = mission(
        (mi.NAV_WAYPOINT, {"n": 0.0, "alt": 10.0}),
        (mi.DO_SET_CAM_TRIGG_DIST, {"p1": spacing, "p3": 1.0}),
        (mi.NAV_WAYPOINT, {"n": length, "alt": 10.0}),
        (mi.DO_SET_CAM_TRIGG_DIST, {"p1": 0.0}),
        (mi.NAV_WAYPOINT, {"n": 0.0, "alt": 10.0}),
    )
    start = at_rest(0.0, 0.0, -10.0)
    nav.start_mission(0.0, start, items)
    flight = Flight(nav, start).run(120.0, until=lambda f: f.nav.mission_finished)
    shots = flight.of(CameraTrigger)
    assert abs(len(shots) - length / spacing) <= 1
    assert [s.index for s in shots] == list(range(len(shots)))
    north = np.array([s.pos_ned_m[0] for s in shots])
    assert north[0] == pytest.approx(0.0, abs=0.02)  # param3 = 1: one shot at once
    assert np.diff(north) == pytest.approx(spacing, abs=0.05)
    assert all(s.source == "distance" for s in shots)
    assert nav.camera.trigger_distance_m == 0.0  # stopped: nothing on the way back
    assert north.max() <= length


def test_image_capture_by_interval_until_stopped():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.IMAGE_START_CAPTURE, {"p2": 1.0, "p3": 0.0}),
        (mi.NAV_LOITER_TIME, {"n": 0.0, "alt": 5.0, "p1": 5.0}),
        (mi.IMAGE_STOP_CAPTURE, {}),
        (mi.NAV_LOITER_TIME, {"n": 0.0, "alt": 5.0, "p1": 3.0}),
        (mi.IMAGE_START_CAPTURE, {"p2": 0.5, "p3": 3.0}),
        (mi.NAV_LOITER_TIME, {"n": 0.0, "alt": 5.0, "p1": 4.0}),
    )
    start = at_rest(0.0, 0.0, -5.0)
    nav.start_mission(0.0, start, items)
    flight = Flight(nav, start).run(30.0, until=lambda f: f.nav.mission_finished)
    times = np.array([s.time_s for s in flight.of(CameraTrigger)])
    first, second = times[times < 5.5], times[times > 5.5]
    assert len(first) == 5  # at 0, 1, ..., 4 s: the stop comes as the 5 s loiter ends
    assert np.diff(first) == pytest.approx(1.0, abs=2 * DT)
    assert len(second) == 3 and np.diff(second) == pytest.approx(0.5, abs=2 * DT)


# --- return to launch (rtl.cpp, rtl_direct.cpp) -----------------------------------------------


def test_rtl_climbs_returns_and_lands_at_home():
    nav = Navigator(NavigatorConfig(), HOME)
    start = at_rest(60.0, -40.0, -15.0)
    nav.return_to_launch(0.0, start)
    flight = Flight(nav, start).run(120.0, until=landed)
    assert flight.phases == [RtlPhase.CLIMB, RtlPhase.RETURN, RtlPhase.LAND, RtlPhase.DONE]
    assert_smooth(flight)
    heights = -flight.pos[:, 2]
    assert heights.max() == pytest.approx(30.0)  # RTL_RETURN_ALT
    horizontal = np.hypot(flight.pos[:, 0], flight.pos[:, 1])
    climbing = horizontal > 71.0
    assert heights[climbing].max() == pytest.approx(30.0)  # climb before moving
    assert np.hypot(flight.vel[:, 0], flight.vel[:, 1]).max() == pytest.approx(5.0)
    assert flight.pos[-1][:2] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert flight.of(Landed) and nav.wants_disarm


def test_rtl_with_land_delay_descends_to_rtl_descend_alt_and_waits():
    nav = Navigator(NavigatorConfig(rtl_land_delay_s=3.0), HOME)
    start = at_rest(30.0, 0.0, -40.0)
    nav.return_to_launch(0.0, start)
    flight = Flight(nav, start).run(120.0, until=landed)
    assert flight.phases == [
        RtlPhase.RETURN, RtlPhase.DESCEND, RtlPhase.HOLD, RtlPhase.LAND, RtlPhase.DONE
    ]  # fmt: skip
    assert -flight.pos[:, 2].min() == pytest.approx(40.0)  # already above RTL_RETURN_ALT
    parked = [
        s for s, e in zip(flight.setpoints, flight.estimates, strict=True)
        if np.allclose(s.pos_ned_m, [0, 0, -10.0]) and np.allclose(s.vel_ned_mps, 0)
    ]  # fmt: skip
    assert len(parked) * DT >= 3.0 - 2 * DT
    assert_smooth(flight)


def test_rtl_altitude_follows_the_cone_near_home():
    config = NavigatorConfig()
    for (n, height), expected in (
        ((6.0, 2.0), 6.0),  # inside RTL_MIN_DIST: cone 45° -> 6 m
        ((3.0, 1.0), 4.0),  # ... but at least 2 NAV_ACC_RAD outside the acceptance radius
        ((1.0, 1.0), 2.0),  # inside the acceptance radius: 2 × distance, not below current
        ((50.0, 2.0), 30.0),  # outside: RTL_RETURN_ALT
        ((50.0, 45.0), 45.0),  # never lower than now
    ):
        nav = Navigator(config, HOME)
        nav.return_to_launch(0.0, at_rest(n, 0.0, -height))
        flight = Flight(nav, at_rest(n, 0.0, -height)).run(30.0)
        assert -flight.pos[:, 2].min() == pytest.approx(max(expected, height)), (n, height)
    no_cone = NavigatorConfig(rtl_cone_ang_deg=0.0)
    nav = Navigator(no_cone, HOME)
    nav.return_to_launch(0.0, at_rest(6.0, 0.0, -2.0))
    flight = Flight(nav, at_rest(6.0, 0.0, -2.0)).run(20.0)
    assert -flight.pos[:, 2].min() == pytest.approx(30.0)


def test_rtl_item_in_a_mission_hands_over_to_return():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_TAKEOFF, {"alt": 5.0}),
        (mi.NAV_WAYPOINT, {"n": 20.0, "alt": 5.0}),
        (mi.NAV_RETURN_TO_LAUNCH, {}),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(150.0, until=landed)
    assert [e.mode for e in flight.of(ModeChanged)] == [NavMode.RTL]
    assert [e.seq for e in flight.of(ItemReached)] == [0, 1, 2]
    assert flight.of(MissionFinished) and flight.of(Landed)
    assert flight.pos[-1][:2] == pytest.approx([0.0, 0.0], abs=1e-6)


def test_rtl_from_the_ground_does_nothing():
    nav = Navigator(NavigatorConfig(), HOME)
    nav.return_to_launch(0.0, at_rest())
    flight = Flight(nav, at_rest()).run(2.0)
    assert nav.rtl_phase is RtlPhase.DONE
    assert np.allclose(flight.pos, 0.0)


# --- bad input --------------------------------------------------------------------------------


def test_unknown_commands_and_bad_frames_are_skipped_with_an_event():
    nav = Navigator(NavigatorConfig(), HOME)
    items = (
        item(0, mi.NAV_TAKEOFF, alt=5.0),
        item(1, 183),  # DO_SET_SERVO: not executed by this vehicle
        item(2, mi.NAV_WAYPOINT, n=5.0, alt=5.0, frame=1),  # MAV_FRAME_LOCAL_NED
        item(3, mi.NAV_WAYPOINT, n=5.0, alt=5.0),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(40.0, until=lambda f: f.nav.mission_finished)
    skipped = flight.of(ItemSkipped)
    assert [(s.seq, s.command) for s in skipped] == [(1, 183), (2, mi.NAV_WAYPOINT)]
    assert [e.seq for e in flight.of(ItemReached)] == [0, 3]
    assert flight.of(MissionFinished)


def test_non_finite_params_fall_back_to_defaults():
    nav = Navigator(NavigatorConfig(), HOME)
    items = (
        item(0, mi.NAV_TAKEOFF, alt=math.nan),  # -> MIS_TAKEOFF_ALT
        item(1, mi.NAV_WAYPOINT, n=10.0, alt=math.nan, p1=math.nan, p2=math.nan),
        item(2, mi.DO_CHANGE_SPEED, p1=math.nan, p2=math.nan),
        item(3, mi.DO_SET_CAM_TRIGG_DIST, p1=math.nan),
        item(4, mi.IMAGE_START_CAPTURE, p2=math.nan, p3=math.nan),  # one image
        item(5, mi.NAV_LOITER_TIME, n=10.0, alt=4.0, p1=math.nan),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(40.0, until=lambda f: f.nav.mission_finished)
    assert [e.seq for e in flight.of(ItemReached)] == [0, 1, 2, 3, 4, 5]
    assert len(flight.of(CameraTrigger)) == 1
    assert -flight.pos[:, 2].min() == pytest.approx(4.0)
    t_waypoint = flight.when(lambda e: isinstance(e, ItemReached) and e.seq == 1)
    at_waypoint = flight.estimates[flight.times.index(t_waypoint)]
    assert at_waypoint.pos_ned_m[2] == pytest.approx(-2.5)  # NaN altitude keeps the current one
    assert nav.cruise_speed_mps == 5.0 and nav.camera.trigger_distance_m == 0.0


def test_setpoints_stay_finite_with_bad_estimates_and_times():
    nav = Navigator(NavigatorConfig(), HOME)
    nav.takeoff(0.0, at_rest(), altitude_m=math.nan)
    bad = VehicleState(np.full(3, math.nan), np.full(3, math.inf), np.zeros(4), np.zeros(3))
    flight = Flight(nav, at_rest())
    flight.run(2.0, script=lambda sp: bad)
    for t in (math.nan, -5.0, math.inf):
        sp = nav.update(t, bad)
        assert np.isfinite(sp.pos_ned_m).all() and math.isfinite(sp.yaw_rad)
    assert all(np.isfinite(s.pos_ned_m).all() for s in flight.setpoints)
    fresh = Navigator(NavigatorConfig(), HOME)
    sp = fresh.update(0.0, bad)
    assert np.isfinite(sp.pos_ned_m).all()
    assert not fresh.start_mission(0.0, at_rest(), ())


def test_set_mission_current_jumps_to_the_item():
    nav = Navigator(NavigatorConfig(), HOME)
    items = mission(
        (mi.NAV_TAKEOFF, {"alt": 5.0}),
        (mi.NAV_WAYPOINT, {"n": 50.0, "alt": 5.0}),
        (mi.NAV_WAYPOINT, {"e": 10.0, "alt": 5.0}),
    )
    nav.start_mission(0.0, at_rest(), items)
    flight = Flight(nav, at_rest()).run(8.0)
    assert nav.mission_current == 1
    assert nav.set_mission_current(2)
    assert not nav.set_mission_current(7)
    flight.run(40.0, until=lambda f: f.nav.mission_finished)
    assert [e.seq for e in flight.of(CurrentChanged)] == [0, 1, 2]
    assert [e.seq for e in flight.of(ItemReached)] == [0, 2]
    assert flight.pos[:, 0].max() < 50.0 - 2.0
    assert_smooth(flight)


# --- closed loop: the real plant and controllers ----------------------------------------------


@pytest.mark.parametrize("name", ["pid", "asmc"])
def test_closed_loop_mission_takeoff_three_waypoints_land(iris, name):
    radius = 1.0
    waypoints = [(10.0, 0.0, 5.0), (10.0, 10.0, 6.0), (0.0, 10.0, 5.0)]
    items = (
        item(0, mi.NAV_TAKEOFF, alt=5.0),
        *(
            item(i + 1, mi.NAV_WAYPOINT, n=n, e=e, alt=a, p2=radius)
            for i, (n, e, a) in enumerate(waypoints)
        ),
        item(4, mi.NAV_LAND, n=0.0, e=10.0, alt=0.0),
    )
    plant = Plant(iris, dt_s=0.001)
    controller = build_controller(name, iris)
    controller.reset()
    nav = Navigator(NavigatorConfig(), HOME)
    assert nav.start_mission(0.0, plant.state, items)
    command = np.zeros(4)
    events = []
    closest = [math.inf] * 3
    disarmed_at = None
    for k in range(60_000):
        if k % 4 == 0:
            state = plant.state
            setpoint = nav.update(plant.time_s, state)
            command = controller.update(state, setpoint, 0.004)
            for event in nav.pop_events():
                events.append((event, state.pos_ned_m.copy()))
            for i, (n, e, _) in enumerate(waypoints):
                miss = math.hypot(state.pos_ned_m[0] - n, state.pos_ned_m[1] - e)
                closest[i] = min(closest[i], miss)
            if nav.wants_disarm and disarmed_at is None:
                disarmed_at = k
        if disarmed_at is not None:
            command = np.zeros(4)  # disarmed: motors stop
            if k - disarmed_at > 1000:
                break
        plant.step(command)
    assert disarmed_at is not None, "never landed"
    reached = [(e.seq, pos) for e, pos in events if isinstance(e, ItemReached)]
    assert [seq for seq, _ in reached] == [0, 1, 2, 3, 4]
    for (seq, pos), (n, e, a) in zip(reached[1:4], waypoints, strict=True):
        assert math.hypot(pos[0] - n, pos[1] - e) <= radius, seq
        assert abs(-pos[2] - a) <= 0.8
    assert max(closest) <= radius
    order = [type(e).__name__ for e, _ in events if not isinstance(e, CameraTrigger)]
    assert order[-3:] == ["Landed", "ItemReached", "MissionFinished"]
    final = plant.state
    assert final.pos_ned_m[2] == pytest.approx(0.0, abs=0.02)  # on the ground
    assert np.linalg.norm(final.vel_ned_mps) < 0.05
    assert math.hypot(final.pos_ned_m[0], final.pos_ned_m[1] - 10.0) < 0.5
