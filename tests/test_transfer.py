"""The mission-protocol client against the vehicle's real MissionServer, in memory.

``SimulatedVehicleLink`` packs and parses every MAVLink 2 frame, drops frames with a seeded
probability in both directions, and runs on a simulated clock, so transfers that need
seconds of retries run in milliseconds and every run is the same.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.transfer import (
    CMD_COMPONENT_ARM_DISARM,
    CMD_DO_SET_MISSION_CURRENT,
    CMD_DO_SET_MODE,
    CMD_MISSION_START,
    CommandRejected,
    MissionRejectedByVehicle,
    RetryPolicy,
    TransferError,
    TransferTimeout,
    arm,
    clear_mission,
    download_mission,
    mission_result_name,
    on_the_wire,
    same_mission,
    send_command,
    set_current_item,
    start_mission,
    upload_mission,
)
from mission.vehicle_link import SimulatedVehicleLink
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem
from sitl.vehicle.mission_store import MissionStore

LAT0, LON0 = 96_000_000, 418_500_000


def survey(n: int, lat_offset: int = 0) -> list[MissionItem]:
    items = [
        MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1,
                    0.0, 0.0, 0.0, math.nan, LAT0, LON0, 30.0),
        MissionItem(1, mi.FRAME_MISSION, mi.DO_CHANGE_SPEED, 0, 1, 1.0, 7.3, -1.0, 0.0, 0, 0, 0.0),
    ]  # fmt: skip
    for seq in range(2, n - 1):
        items.append(
            MissionItem(seq, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_WAYPOINT, 0, 1,
                        0.0, 2.0, 0.0, math.nan, LAT0 + lat_offset + 1500 * seq,
                        LON0 + 25_000 * (seq % 2), 30.1)
        )  # fmt: skip
    items.append(
        MissionItem(n - 1, mi.FRAME_MISSION, mi.NAV_RETURN_TO_LAUNCH, 0, 1,
                    0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)
    )  # fmt: skip
    return items


def link(loss: float = 0.0, seed: int = 0, **kw) -> SimulatedVehicleLink:
    return SimulatedVehicleLink(loss=loss, rng=np.random.default_rng(seed), **kw)


# -- upload / download ------------------------------------------------------------------------


def test_500_items_round_trip_and_the_window_saves_round_trips():
    items = survey(500)
    timings = {}
    for window in (1, 4):
        vehicle = link()
        report = upload_mission(vehicle, items, policy=RetryPolicy(window=window))
        assert report.items == 500 and report.stats.resent == 0 and report.stats.attempts == 1
        assert same_mission(vehicle.store.items, items)
        assert same_mission(download_mission(vehicle), items)
        timings[window] = report.stats.elapsed_s
    # One vehicle poll (4 ms) per item strictly request by request; a quarter with 4 ahead.
    assert timings[1] == pytest.approx(500 * 0.004, rel=0.02)
    assert timings[4] < 0.3 * timings[1]


def test_every_seeded_trial_at_20_percent_loss_both_ways_succeeds_and_round_trips():
    items = survey(40)
    retried = sent = dropped = 0
    for seed in range(100):
        vehicle = link(loss=0.2, seed=seed)
        report = upload_mission(vehicle, items)
        assert same_mission(vehicle.store.items, items), seed
        assert same_mission(download_mission(vehicle), items), seed
        retried += report.stats.resent > 0
        sent, dropped = sent + vehicle.frames_sent, dropped + vehicle.frames_dropped
    assert 0.18 < dropped / sent < 0.22  # the loss really happened
    assert retried > 90  # and the retries were exercised


def test_progress_is_reported_up_to_the_total():
    seen: list[tuple[int, int]] = []
    upload_mission(link(loss=0.2, seed=3), survey(12), on_progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (12, 12)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_lost_final_ack_is_recovered_by_resending_the_last_item():
    dropped = []

    def drop(direction, message):
        if direction == "down" and message.get_type() == "MISSION_ACK" and len(dropped) < 2:
            dropped.append(message)
            return True
        return False

    vehicle = link(drop=drop)
    report = upload_mission(vehicle, survey(10))
    assert len(dropped) == 2 and report.stats.attempts == 1
    assert report.stats.resent >= 2


def test_lost_count_is_sent_again():
    dropped = []

    def drop(direction, message):
        if message.get_type() == "MISSION_COUNT" and not dropped:
            dropped.append(message)
            return True
        return False

    vehicle = link(drop=drop)
    upload_mission(vehicle, survey(10))
    assert dropped and same_mission(vehicle.store.items, survey(10))


def test_rejected_item_names_the_code_and_keeps_the_previous_mission():
    vehicle = link()
    first = survey(10)
    upload_mission(vehicle, first)
    bad = list(survey(10, lat_offset=500))
    bad[4] = MissionItem(4, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, 999, 0, 1,
                         0.0, 0.0, 0.0, 0.0, LAT0, LON0, 30.0)  # fmt: skip
    with pytest.raises(MissionRejectedByVehicle, match="MAV_MISSION_UNSUPPORTED") as caught:
        upload_mission(vehicle, bad)
    assert caught.value.code_name == "MAV_MISSION_UNSUPPORTED" and not caught.value.retryable
    assert same_mission(vehicle.store.items, first)


def test_too_many_items_is_no_space():
    vehicle = link(store=MissionStore(capacity=20))
    with pytest.raises(MissionRejectedByVehicle, match="MAV_MISSION_NO_SPACE"):
        upload_mission(vehicle, survey(21))


def test_a_silent_vehicle_times_out_after_every_attempt_and_keeps_its_mission():
    vehicle = link()
    upload_mission(vehicle, survey(8))
    vehicle.loss = 0.999999
    policy = RetryPolicy(patience_s=2.0, attempts=2)
    with pytest.raises(TransferTimeout, match=r"no answer .* within 2 s.*after 2 attempts"):
        upload_mission(vehicle, survey(12), policy=policy)
    assert 4.0 <= vehicle.now() - 0.0 < 10.0
    assert same_mission(vehicle.store.items, survey(8))


def test_a_link_dying_mid_upload_leaves_the_old_mission_and_the_next_upload_works():
    vehicle = link()
    old, new = survey(8), survey(60, lat_offset=700)
    upload_mission(vehicle, old)

    def cut(done, total):
        if done >= 20:
            vehicle.loss = 0.999999

    with pytest.raises(TransferTimeout, match="went silent after asking for item"):
        upload_mission(vehicle, new, policy=RetryPolicy(attempts=1), on_progress=cut)
    assert same_mission(vehicle.store.items, old)
    vehicle.loss = 0.0
    upload_mission(vehicle, new)  # the vehicle dropped the stale transfer (5 s) or restarted
    assert same_mission(download_mission(vehicle), new)


def test_overall_timeout_bounds_the_operation():
    vehicle = link(loss=0.999999)
    with pytest.raises(TransferTimeout, match=r"1\.5 s timeout"):
        download_mission(vehicle, timeout_s=1.5)
    assert vehicle.now() == pytest.approx(1.5, abs=0.01)


def test_empty_upload_and_clear_remove_the_mission():
    vehicle = link(loss=0.2, seed=7)
    upload_mission(vehicle, survey(10))
    clear_mission(vehicle)
    assert len(vehicle.store) == 0 and download_mission(vehicle) == []
    upload_mission(vehicle, survey(10))
    upload_mission(vehicle, [])
    assert len(vehicle.store) == 0


def test_items_that_cannot_be_sent_are_refused_before_anything_is_sent():
    vehicle = link()
    items = survey(5)
    with pytest.raises(TransferError, match="item 1 has seq 2"):
        upload_mission(vehicle, [items[0], items[2]])
    too_far = [MissionItem(0, 6, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, 2**31, 0, 10.0)]
    with pytest.raises(TransferError, match="x=2147483648 is not an int32"):
        upload_mission(vehicle, too_far)
    assert vehicle.frames_sent == 0


def test_download_marks_the_current_item_and_float32_values_compare_equal():
    vehicle = link()
    items = survey(6)
    upload_mission(vehicle, items)
    vehicle.store.set_current(3)
    got = download_mission(vehicle)
    assert [i.current for i in got] == [0, 0, 0, 1, 0, 0]
    assert got[1].param2 != items[1].param2  # 7.3 travels as float32 ...
    assert got[1].param2 == on_the_wire(items[1]).param2  # ... and compares as such
    assert same_mission(got, items) and not same_mission(got, items, with_current=True)


def test_policy_rejects_nonsense():
    with pytest.raises(ValueError, match=r"window must be 1\.\.8"):
        RetryPolicy(window=12)
    with pytest.raises(ValueError, match="patience_s"):
        RetryPolicy(patience_s=math.nan)
    assert mission_result_name(4) == "MAV_MISSION_NO_SPACE"


# -- commands ---------------------------------------------------------------------------------


class FakeAutopilot:
    """Answers COMMAND_LONG with scripted results and records what it was sent."""

    def __init__(self, results=None):
        self.results = list(results or [])
        self.seen = []

    def __call__(self, message) -> int:
        self.seen.append(message)
        return self.results.pop(0) if self.results else 0


def test_start_by_mode_and_by_command_with_loss():
    autopilot = FakeAutopilot()
    vehicle = link(loss=0.2, seed=11, on_command=autopilot)
    start_mission(vehicle)
    start_mission(vehicle, method="command")
    set_current_item(vehicle, 3)
    modes = [m for m in autopilot.seen if m.command == CMD_DO_SET_MODE]
    assert (modes[0].param1, modes[0].param2, modes[0].param3) == (1, 4, 4)
    assert any(m.command == CMD_MISSION_START for m in autopilot.seen)
    current = [m for m in autopilot.seen if m.command == CMD_DO_SET_MISSION_CURRENT]
    assert current[0].param1 == 3 and math.isnan(current[0].param2)


def test_repeated_commands_count_their_confirmation_up():
    autopilot = FakeAutopilot()
    dropped = []

    def drop(direction, message):
        if direction == "down" and message.get_type() == "COMMAND_ACK" and len(dropped) < 2:
            dropped.append(message)
            return True
        return False

    vehicle = link(on_command=autopilot, drop=drop)
    send_command(vehicle, CMD_MISSION_START)
    assert [m.confirmation for m in autopilot.seen] == [0, 1, 2]


def test_rejection_is_named_and_arm_waits_for_the_checks():
    vehicle = link(on_command=FakeAutopilot([2]))
    with pytest.raises(CommandRejected, match="MAV_RESULT_DENIED"):
        start_mission(vehicle)
    autopilot = FakeAutopilot([1, 1, 1, 0])  # TEMPORARILY_REJECTED three times
    vehicle = link(on_command=autopilot)
    arm(vehicle, wait_s=10)
    assert [m.command for m in autopilot.seen] == [CMD_COMPONENT_ARM_DISARM] * 4
    assert 3.0 <= vehicle.now() < 4.0
    with pytest.raises(CommandRejected, match="TEMPORARILY_REJECTED"):
        arm(link(on_command=FakeAutopilot([1] * 50)), wait_s=3)


def test_in_progress_extends_the_wait_without_repeating():
    vehicle = link(on_command=FakeAutopilot([5]))  # IN_PROGRESS, then silence
    with pytest.raises(TransferTimeout, match="no COMMAND_ACK"):
        send_command(vehicle, CMD_MISSION_START, policy=RetryPolicy(patience_s=1.0))
    assert 2.9 < vehicle.now() < 3.5
