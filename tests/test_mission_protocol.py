"""Mission store and the vehicle's mission protocol, driven by a real pymavlink MAVLink 2 peer.

The GCS and the vehicle are two ``mavlink2.MAVLink`` objects writing into in-memory byte
buffers; every message is packed and parsed again, so framing, CRC extras and MAVLink 2
extension fields (mission_type) are exercised as on a socket. Time is simulated.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from sitl.mavlink.mission_protocol import (
    GETLIST,
    IDLE,
    SENDLIST,
    MissionServer,
)
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem
from sitl.vehicle.mission_store import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_PARAM1,
    MAV_MISSION_INVALID_PARAM2,
    MAV_MISSION_INVALID_PARAM5_X,
    MAV_MISSION_INVALID_PARAM6_Y,
    MAV_MISSION_INVALID_PARAM7,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MAX_MISSION_ITEMS,
    MissionRejected,
    MissionStore,
    crc32part,
    mission_crc32,
    validate_mission,
)

VEHICLE = (1, 1)
GCS = (255, 190)
OTHER_GCS = (245, 190)

# -- helpers ---------------------------------------------------------------------------


def wp(seq, lat=18.08, lon=-15.96, alt=20.0, frame=mi.FRAME_GLOBAL_RELATIVE_ALT_INT, **kw):
    fields = dict(
        seq=seq, frame=frame, command=mi.NAV_WAYPOINT, current=0, autocontinue=1,
        param1=0.0, param2=2.0, param3=0.0, param4=math.nan,
        x=round(lat * 1e7), y=round(lon * 1e7), z=alt,
    )  # fmt: skip
    fields.update(kw)
    return MissionItem(**fields)


def cmd(seq, command, p1=0.0, p2=0.0, p3=0.0, p4=0.0, frame=mi.FRAME_MISSION):
    return MissionItem(seq, frame, command, 0, 1, p1, p2, p3, p4, 0, 0, 0.0)


def survey_mission(n=10):
    """A 10-item survey: takeoff, speed, camera on, waypoints, camera off, RTL."""
    items = [
        MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1,
                    0.0, 0.0, 0.0, math.nan, 180800000, -159600000, 20.0),
        cmd(1, mi.DO_CHANGE_SPEED, 1.0, 5.0, -1.0),
        cmd(2, mi.DO_SET_CAM_TRIGG_DIST, 5.5, 0.0, 1.0),
    ]  # fmt: skip
    seq = 3
    while seq < n - 2:
        items.append(wp(seq, lat=18.081 - 0.001 * seq, lon=-15.961 + 0.0005 * seq))
        seq += 1
    items.append(cmd(seq, mi.DO_SET_CAM_TRIGG_DIST, 0.0, 0.0, 1.0))
    items.append(cmd(seq + 1, mi.NAV_RETURN_TO_LAUNCH))
    assert len(items) == n
    return items


def key(item: MissionItem):
    """An item as a comparable tuple (NaN equal to NaN; seq/current left out)."""
    vals = (item.frame, item.command, item.autocontinue, item.param1, item.param2,
            item.param3, item.param4, item.x, item.y, item.z, item.mission_type)  # fmt: skip
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in vals)


class _Buffer:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> None:
        self.data += b

    def take(self) -> bytes:
        out = bytes(self.data)
        self.data.clear()
        return out


class Peer:
    """One side of the link: a MAVLink 2 sender and its own parser for what arrives."""

    def __init__(self, sysid: int, compid: int, outbox: _Buffer) -> None:
        self.mav = mavlink2.MAVLink(outbox, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)


class Harness:
    """A vehicle MissionServer and any number of GCS peers, over in-memory buffers."""

    def __init__(self, store: MissionStore | None = None, **server_kw) -> None:
        self.store = store if store is not None else MissionStore()
        self.to_gcs = _Buffer()
        self.vehicle = Peer(*VEHICLE, self.to_gcs)
        self.changes: list[str] = []
        self.server = MissionServer(
            self.store, self.vehicle.mav, on_change=self.changes.append, **server_kw
        )
        self.t = 0.0
        self._gcs: dict[tuple[int, int], tuple[Peer, _Buffer]] = {}

    def gcs(self, ident=GCS) -> mavlink2.MAVLink:
        if ident not in self._gcs:
            box = _Buffer()
            self._gcs[ident] = (Peer(*ident, box), box)
        return self._gcs[ident][0].mav

    def deliver(self, drop=lambda msg: False) -> int:
        """Feed what the GCS peers sent to the vehicle (``drop`` filters it); count handled."""
        handled = 0
        for _peer, box in self._gcs.values():
            for msg in self.vehicle.parser.parse_buffer(box.take()) or []:
                if not drop(msg):
                    handled += self.server.handle(msg, self.t)
        return handled

    def replies(self) -> list:
        """Everything the vehicle sent since the last call, parsed by a GCS."""
        parser = mavlink2.MAVLink(None, *GCS)
        return list(parser.parse_buffer(self.to_gcs.take()) or [])

    def advance(self, dt: float) -> None:
        self.t += dt
        self.server.tick(self.t)


def send_item(gcs, item: MissionItem, *, legacy=False, target=VEHICLE):
    if legacy:
        scale = 1e-7 if item.frame in mi.GLOBAL_FRAMES else 1.0
        gcs.mission_item_send(*target, item.seq, item.frame, item.command, item.current,
                              item.autocontinue, item.param1, item.param2, item.param3,
                              item.param4, item.x * scale, item.y * scale, item.z,
                              item.mission_type)  # fmt: skip
    else:
        gcs.mission_item_int_send(*target, item.seq, item.frame, item.command, item.current,
                                  item.autocontinue, item.param1, item.param2, item.param3,
                                  item.param4, item.x, item.y, item.z,
                                  item.mission_type)  # fmt: skip


def upload(h: Harness, items, *, ident=GCS, legacy=False, drop=lambda m: False, max_steps=400):
    """A MAVSDK-like uploader: COUNT, answer each request, return the final MISSION_ACK."""
    gcs = h.gcs(ident)
    gcs.mission_count_send(*VEHICLE, len(items), 0)
    for _ in range(max_steps):
        h.deliver(drop)
        for msg in h.replies():
            kind = msg.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                assert (msg.target_system, msg.target_component) == ident
                send_item(gcs, items[msg.seq], legacy=legacy)
            elif kind == "MISSION_ACK":
                assert (msg.target_system, msg.target_component) == ident
                return msg
        h.advance(0.05)
    raise AssertionError("upload did not finish")


def download(h: Harness, *, legacy=False, mission_type=0):
    """A GCS download: REQUEST_LIST, request each item, final ACK; returns (count, items)."""
    gcs = h.gcs()
    gcs.mission_request_list_send(*VEHICLE, mission_type)
    h.deliver()
    (count_msg,) = [m for m in h.replies() if m.get_type() == "MISSION_COUNT"]
    assert count_msg.mission_type == mission_type
    got = []
    for seq in range(count_msg.count):
        if legacy:
            gcs.mission_request_send(*VEHICLE, seq, mission_type)
        else:
            gcs.mission_request_int_send(*VEHICLE, seq, mission_type)
        h.deliver()
        (item,) = h.replies()
        assert item.get_type() == ("MISSION_ITEM" if legacy else "MISSION_ITEM_INT")
        assert item.seq == seq and (item.target_system, item.target_component) == GCS
        got.append(item)
    gcs.mission_ack_send(*VEHICLE, MAV_MISSION_ACCEPTED, mission_type)
    h.deliver()
    assert h.replies() == []
    return count_msg.count, got


def as_item(msg) -> MissionItem:
    return MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                       msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z,
                       msg.mission_type)  # fmt: skip


def of_type(msgs, kind):
    return [m for m in msgs if m.get_type() == kind]


# -- MissionStore ----------------------------------------------------------------------


def _crc32_bitwise(data: bytes, crc: int) -> int:
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


def test_crc32part_is_px4s_uninverted_crc():
    data = bytes(range(40))
    assert crc32part(data, 0) == _crc32_bitwise(data, 0)
    assert crc32part(data[20:], crc32part(data[:20], 0)) == crc32part(data, 0)
    assert crc32part(b"x", 0x12345678) == _crc32_bitwise(b"x", 0x12345678)


def test_mission_id_is_crc_over_packed_items():
    items = survey_mission()
    crc = 0
    for it in items:
        rec = struct.pack("<BHB4fiif", it.frame, it.command, it.autocontinue, it.param1,
                          it.param2, it.param3, it.param4, it.x, it.y, it.z)  # fmt: skip
        crc = _crc32_bitwise(rec, crc)
    store = MissionStore()
    assert store.replace(items) == crc == store.mission_id == mission_crc32(items)
    assert store.items == tuple(items) and store.current_seq == 0
    store.clear()
    assert store.items == () and store.mission_id == 0


def test_store_replace_is_all_or_nothing():
    store = MissionStore()
    good = survey_mission()
    mid = store.replace(good)
    bad = list(good)
    bad[4] = wp(4, lat=95.0)
    with pytest.raises(MissionRejected) as exc:
        store.replace(bad)
    assert (exc.value.result, exc.value.index) == (MAV_MISSION_INVALID_PARAM5_X, 4)
    with pytest.raises(MissionRejected) as exc:
        store.replace([wp(0), wp(2)])
    assert (exc.value.result, exc.value.index) == (MAV_MISSION_INVALID_SEQUENCE, 1)
    assert store.items == tuple(good) and store.mission_id == mid
    too_many = [wp(i) for i in range(MAX_MISSION_ITEMS + 1)]
    assert validate_mission(too_many) == (MAV_MISSION_NO_SPACE, MAX_MISSION_ITEMS)
    store.replace(too_many[:MAX_MISSION_ITEMS])
    assert len(store) == MAX_MISSION_ITEMS


def test_store_current_seq():
    store = MissionStore()
    assert not store.set_current(0)
    items = survey_mission()
    items[0] = MissionItem(**{**items[0].__dict__, "current": 0})
    items[5] = MissionItem(**{**items[5].__dict__, "current": 1})
    store.replace(items)
    assert store.current_seq == 5
    assert store.set_current(9) and store.current_seq == 9
    assert not store.set_current(10) and not store.set_current(-1)
    assert not store.set_current(True) and store.current_seq == 9


@pytest.mark.parametrize(
    ("item", "code"),
    [
        (wp(0), MAV_MISSION_ACCEPTED),
        (wp(0, frame=mi.FRAME_GLOBAL), MAV_MISSION_ACCEPTED),
        (wp(0, frame=mi.FRAME_MISSION), MAV_MISSION_UNSUPPORTED_FRAME),
        (wp(0, frame=1), MAV_MISSION_UNSUPPORTED_FRAME),  # LOCAL_NED
        (cmd(0, mi.DO_CHANGE_SPEED, frame=mi.FRAME_GLOBAL_RELATIVE_ALT), 2),
        (cmd(0, 177), MAV_MISSION_UNSUPPORTED),  # DO_JUMP: not executed here
        (wp(0, command=31), MAV_MISSION_UNSUPPORTED),  # LOITER_TO_ALT
        (wp(0, lat=95.0), MAV_MISSION_INVALID_PARAM5_X),
        (wp(0, lon=-181.0), MAV_MISSION_INVALID_PARAM6_Y),
        (wp(0, param1=-1.0), MAV_MISSION_INVALID_PARAM1),
        (wp(0, param2=-0.5), MAV_MISSION_INVALID_PARAM2),
        (wp(0, param4=math.inf), 9),
        (wp(0, z=math.nan), MAV_MISSION_INVALID_PARAM7),
        (wp(0, z=1e6), MAV_MISSION_INVALID_PARAM7),
        (wp(0, param1=math.nan), MAV_MISSION_ACCEPTED),  # NaN = default hold
        (wp(0, mission_type=1), MAV_MISSION_ERROR),
        (wp(0, current=2), 5),
        (wp(MAX_MISSION_ITEMS), MAV_MISSION_NO_SPACE),
        (wp(-1), MAV_MISSION_INVALID_SEQUENCE),
        (cmd(0, mi.DO_SET_CAM_TRIGG_DIST, -5.0), MAV_MISSION_INVALID_PARAM1),
        (cmd(0, mi.DO_CHANGE_SPEED, 1.0, -3.0), MAV_MISSION_INVALID_PARAM2),
        (cmd(0, mi.NAV_LOITER_TIME, 10.0), 2),  # position command, MISSION frame
        (MissionItem(0, 3, mi.NAV_LOITER_TIME, 0, 1, -1.0, 0, 0, 0, 1, 1, 10.0), 6),
        (MissionItem(0, 3, mi.NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, -5.0), 12),
        (MissionItem(0, 3, mi.NAV_LAND, 0, 1, 0, 0, 0, math.nan, 1, 1, math.nan), 0),
    ],
)
def test_validate_codes(item, code):
    assert MissionStore().validate(item) == code


def test_validate_expected_seq():
    assert MissionStore().validate(wp(3), expected_seq=2) == MAV_MISSION_INVALID_SEQUENCE


# -- upload / download -----------------------------------------------------------------


def test_upload_download_round_trip_10_items():
    h = Harness()
    items = survey_mission(10)
    ack = upload(h, items)
    assert ack.type == MAV_MISSION_ACCEPTED and ack.mission_type == 0
    assert h.server.state == IDLE and not h.store.transfer_in_progress
    assert [key(i) for i in h.store.items] == [key(i) for i in items]
    assert h.store.mission_id == mission_crc32(items)
    assert h.changes == ["mission"] and h.server.clear_changed() and not h.server.changed

    count, got = download(h)
    assert count == 10
    assert [key(as_item(m)) for m in got] == [key(i) for i in items]
    assert [m.current for m in got] == [1] + [0] * 9
    assert h.server.state == IDLE


def test_upload_requests_are_int_and_addressed_to_sender():
    h = Harness()
    h.gcs().mission_count_send(*VEHICLE, 3, 0)
    h.deliver()
    (req,) = h.replies()
    assert req.get_type() == "MISSION_REQUEST_INT"
    assert (req.seq, req.target_system, req.target_component, req.mission_type) == (0, *GCS, 0)
    assert req.get_srcSystem() == 1 and req.get_srcComponent() == 1
    assert h.server.state == GETLIST


def test_lost_item_is_requested_again_after_250ms():
    h = Harness()
    items = survey_mission()
    gcs = h.gcs()
    gcs.mission_count_send(*VEHICLE, len(items), 0)
    h.deliver()
    for seq in range(3):
        (req,) = h.replies()
        assert req.seq == seq
        send_item(gcs, items[seq])
        h.deliver(drop=lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == 2)
    assert h.replies() == []  # item 2 lost on the way
    h.advance(0.2)
    assert h.replies() == []  # not yet 250 ms
    h.advance(0.06)
    (req,) = h.replies()
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 2
    h.advance(0.26)
    assert [m.seq for m in h.replies()] == [2]  # keeps asking
    ack = upload_rest(h, items, first_seq=2)
    assert ack.type == MAV_MISSION_ACCEPTED
    assert [key(i) for i in h.store.items] == [key(i) for i in items]


def upload_rest(h, items, first_seq):
    gcs = h.gcs()
    send_item(gcs, items[first_seq])
    for _ in range(100):
        h.deliver()
        for msg in h.replies():
            if msg.get_type() == "MISSION_REQUEST_INT":
                send_item(gcs, items[msg.seq])
            elif msg.get_type() == "MISSION_ACK":
                return msg
    raise AssertionError("no ack")


def test_upload_survives_random_loss():
    h = Harness()
    items = survey_mission()
    state = {"n": 0}

    def drop(msg):  # deterministic: every third GCS message is lost
        state["n"] += 1
        return state["n"] % 3 == 0 and msg.get_type() != "MISSION_COUNT"

    ack = upload(h, items, drop=drop)
    assert ack.type == MAV_MISSION_ACCEPTED
    assert [key(i) for i in h.store.items] == [key(i) for i in items]


def test_timeout_after_5s_aborts_and_keeps_old_mission():
    h = Harness()
    old = survey_mission()
    assert upload(h, old).type == MAV_MISSION_ACCEPTED
    old_id = h.store.mission_id
    new = [wp(i, alt=30.0) for i in range(5)]
    gcs = h.gcs()
    gcs.mission_count_send(*VEHICLE, 5, 0)
    h.deliver()
    for seq in range(2):
        (req,) = h.replies()
        assert req.seq == seq
        send_item(gcs, new[seq])
        h.deliver()
    # silence from the GCS: re-requests every 250 ms, then give up at 5 s
    requests, t0 = [], h.t
    while h.t < t0 + 4.9:
        h.advance(0.05)
        requests += of_type(h.replies(), "MISSION_REQUEST_INT")
    assert requests and all(r.seq == 2 for r in requests)
    assert h.server.state == GETLIST
    h.advance(0.2)
    out = h.replies()
    assert h.server.state == IDLE and not h.store.transfer_in_progress
    assert of_type(out, "MISSION_ACK") == []  # PX4 sends no ACK on timeout
    (text,) = of_type(out, "STATUSTEXT")
    assert text.text == "Operation timeout" and text.severity == 2
    assert h.store.mission_id == old_id and [key(i) for i in h.store.items] == [key(i) for i in old]
    h.advance(1.0)
    assert h.replies() == []
    # a late item now gets an error, and a fresh upload works
    send_item(gcs, new[2])
    h.deliver()
    (ack,) = of_type(h.replies(), "MISSION_ACK")
    assert ack.type == MAV_MISSION_ERROR
    assert upload(h, new).type == MAV_MISSION_ACCEPTED
    assert len(h.store.items) == 5


@pytest.mark.parametrize(
    ("bad", "code"),
    [
        (MissionItem(3, 3, 31, 0, 1, 0, 0, 0, 0, 180000000, -159000000, 20.0), 3),
        (wp(3, frame=mi.FRAME_MISSION), MAV_MISSION_UNSUPPORTED_FRAME),
        (wp(3, frame=8), MAV_MISSION_UNSUPPORTED_FRAME),  # BODY_NED
        (wp(3, lat=95.0), MAV_MISSION_INVALID_PARAM5_X),
        (wp(3, param2=-1.0), MAV_MISSION_INVALID_PARAM2),
        (wp(3, z=math.inf), MAV_MISSION_INVALID_PARAM7),
        (cmd(3, mi.DO_CHANGE_SPEED, 1.0, math.inf), MAV_MISSION_INVALID_PARAM2),
    ],
)
def test_bad_item_gets_its_code_and_store_is_unchanged(bad, code):
    h = Harness()
    old = survey_mission()
    upload(h, old)
    old_id = h.store.mission_id
    h.changes.clear()
    new = [wp(i, alt=40.0) for i in range(6)]
    new[3] = bad
    ack = upload(h, new)
    assert ack.type == code
    assert h.store.mission_id == old_id and len(h.store.items) == len(old)
    assert h.server.state == IDLE and not h.store.transfer_in_progress and h.changes == []
    # nothing more is requested after the error
    h.advance(1.0)
    assert of_type(h.replies(), "MISSION_REQUEST_INT") == []


def test_out_of_order_item_is_ignored_and_expected_one_rerequested():
    h = Harness()
    items = [wp(i) for i in range(4)]
    gcs = h.gcs()
    gcs.mission_count_send(*VEHICLE, 4, 0)
    h.deliver()
    h.replies()
    send_item(gcs, items[0])
    h.deliver()
    assert [m.seq for m in h.replies()] == [1]
    send_item(gcs, items[2])  # skips 1
    h.deliver()
    assert h.replies() == [] and h.server.state == GETLIST
    h.advance(0.3)
    assert [(m.get_type(), m.seq) for m in h.replies()] == [("MISSION_REQUEST_INT", 1)]
    assert upload_rest(h, items, 1).type == MAV_MISSION_ACCEPTED


def test_gcs_stuck_on_wrong_seq_gets_invalid_sequence():
    h = Harness()
    h.store.replace([wp(0)])
    items = [wp(i) for i in range(3)]
    items[1] = wp(2)  # the GCS always answers request 1 with item 2
    ack = upload(h, items)
    assert ack.type == MAV_MISSION_INVALID_SEQUENCE
    assert h.server.state == IDLE and len(h.store.items) == 1


def test_duplicate_last_item_is_acked_again():
    h = Harness()
    items = [wp(i) for i in range(3)]
    assert upload(h, items).type == MAV_MISSION_ACCEPTED
    send_item(h.gcs(), items[2])  # the GCS missed our ACK
    h.deliver()
    (ack,) = h.replies()
    assert ack.type == MAV_MISSION_ACCEPTED


def test_count_zero_clears():
    h = Harness()
    upload(h, survey_mission())
    h.changes.clear()
    h.gcs().mission_count_send(*VEHICLE, 0, 0)
    h.deliver()
    (ack,) = h.replies()
    assert ack.get_type() == "MISSION_ACK" and ack.type == MAV_MISSION_ACCEPTED
    assert h.store.items == () and h.store.mission_id == 0 and h.changes == ["mission"]
    assert download(h)[0] == 0


def test_too_many_items_no_space():
    h = Harness()
    h.gcs().mission_count_send(*VEHICLE, MAX_MISSION_ITEMS + 1, 0)
    h.deliver()
    (ack,) = h.replies()
    assert ack.type == MAV_MISSION_NO_SPACE and h.server.state == IDLE


def test_clear_all():
    h = Harness()
    upload(h, survey_mission())
    gcs = h.gcs()
    gcs.mission_clear_all_send(*VEHICLE, 0)
    h.deliver()
    (ack,) = h.replies()
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, 0)
    assert h.store.items == ()
    gcs.mission_clear_all_send(*VEHICLE, 1)  # fence: nothing stored, still accepted
    h.deliver()
    (ack,) = h.replies()
    assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, 1)
    gcs.mission_clear_all_send(*VEHICLE, 7)  # no such mission type
    h.deliver()
    (ack,) = h.replies()
    assert ack.type == MAV_MISSION_ERROR


def test_set_current():
    h = Harness()
    upload(h, survey_mission())
    h.changes.clear()
    h.gcs().mission_set_current_send(*VEHICLE, 6)
    h.deliver()
    assert of_type(h.replies(), "MISSION_ACK") == []  # PX4 sends no ACK
    assert h.store.current_seq == 6 and h.changes == ["current"]
    h.gcs().mission_set_current_send(*VEHICLE, 10)  # not in the list
    h.deliver()
    out = h.replies()
    assert of_type(out, "MISSION_ACK") == [] and len(of_type(out, "STATUSTEXT")) == 1
    assert h.store.current_seq == 6 and h.changes == ["current"]
    _, got = download(h)
    assert [m.current for m in got] == [0] * 6 + [1] + [0] * 3


def test_legacy_float_items_upload_and_download():
    h = Harness()
    items = survey_mission()
    gcs = h.gcs()
    gcs.mission_count_send(*VEHICLE, len(items), 0)
    kinds = []
    for _ in range(50):
        h.deliver()
        out = h.replies()
        for msg in out:
            kinds.append(msg.get_type())
            if msg.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                send_item(gcs, items[msg.seq], legacy=True)
        if "MISSION_ACK" in kinds:
            break
    # first request INT; after the GCS answered with MISSION_ITEM, legacy requests
    assert kinds[0] == "MISSION_REQUEST_INT"
    assert set(kinds[1:-1]) == {"MISSION_REQUEST"} and kinds[-1] == "MISSION_ACK"
    stored = h.store.items
    assert len(stored) == len(items)
    for a, b in zip(stored, items, strict=True):
        assert (a.frame, a.command) == (b.frame, b.command)
        assert abs(a.x - b.x) <= 20 and abs(a.y - b.y) <= 20  # float32 degrees: ~1e-6°
    _, got = download(h, legacy=True)
    assert [round(m.x * 1e7) if m.frame in mi.GLOBAL_FRAMES else m.x for m in got] == [
        i.x for i in stored
    ]


def test_gcs_refusing_int_requests_gets_float_requests():
    h = Harness()
    gcs = h.gcs()
    gcs.mission_count_send(*VEHICLE, 2, 0)
    h.deliver()
    assert h.replies()[0].get_type() == "MISSION_REQUEST_INT"
    gcs.mission_ack_send(*VEHICLE, MAV_MISSION_UNSUPPORTED, 0)
    h.deliver()
    (req,) = h.replies()
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST", 0)


def test_second_gcs_is_refused_while_uploading():
    h = Harness()
    items = [wp(i) for i in range(4)]
    gcs = h.gcs()
    gcs.mission_count_send(*VEHICLE, 4, 0)
    h.deliver()
    h.replies()
    send_item(gcs, items[0])
    h.deliver()
    h.replies()
    h.gcs(OTHER_GCS).mission_count_send(*VEHICLE, 2, 0)
    h.deliver()
    (ack,) = h.replies()
    assert ack.type == MAV_MISSION_ERROR and (ack.target_system, ack.target_component) == (
        OTHER_GCS
    )
    send_item(h.gcs(OTHER_GCS), items[1])  # its items are refused too
    h.deliver()
    (ack,) = of_type(h.replies(), "MISSION_ACK")
    assert ack.type == MAV_MISSION_ERROR and ack.target_system == OTHER_GCS[0]
    assert upload_rest(h, items, 1).type == MAV_MISSION_ACCEPTED


def test_upload_on_another_link_is_refused():
    store = MissionStore()
    a, b = Harness(store), Harness(store)
    a.gcs().mission_count_send(*VEHICLE, 3, 0)
    a.deliver()
    assert a.server.state == GETLIST and store.transfer_in_progress
    b.gcs().mission_count_send(*VEHICLE, 1, 0)
    b.deliver()
    (ack,) = b.replies()
    assert ack.type == MAV_MISSION_ERROR and b.server.state == IDLE
    a.advance(5.1)  # a times out and releases the lock
    assert not store.transfer_in_progress
    assert upload(b, [wp(0)]).type == MAV_MISSION_ACCEPTED


def test_fence_and_rally_are_empty():
    h = Harness()
    for mission_type in (1, 2):
        assert download(h, mission_type=mission_type)[0] == 0
        h.gcs().mission_count_send(*VEHICLE, 0, mission_type)
        h.deliver()
        (ack,) = h.replies()
        assert (ack.type, ack.mission_type) == (MAV_MISSION_ACCEPTED, mission_type)
        h.gcs().mission_count_send(*VEHICLE, 4, mission_type)
        h.deliver()
        (ack,) = h.replies()
        assert (ack.type, ack.mission_type) == (MAV_MISSION_NO_SPACE, mission_type)
        assert h.server.state == IDLE


def test_messages_for_someone_else_are_ignored():
    h = Harness()
    gcs = h.gcs()
    gcs.mission_count_send(2, 1, 3, 0)  # another vehicle
    gcs.mission_request_list_send(1, 50, 0)  # another component
    gcs.mission_clear_all_send(2, 0, 0)
    assert h.deliver() == 3  # mission messages, handled by ignoring them
    assert h.replies() == [] and h.server.state == IDLE
    gcs.mission_request_list_send(1, 0, 0)  # component 0 = all
    h.deliver()
    assert of_type(h.replies(), "MISSION_COUNT")
    gcs.heartbeat_send(6, 8, 0, 0, 0)
    assert h.deliver() == 0  # not a mission message


def test_download_errors():
    h = Harness()
    upload(h, [wp(i) for i in range(3)])
    gcs = h.gcs()
    gcs.mission_request_int_send(*VEHICLE, 0, 0)  # no download running: ignored (PX4)
    h.deliver()
    assert h.replies() == []
    gcs.mission_request_list_send(*VEHICLE, 0)
    h.deliver()
    h.replies()
    assert h.server.state == SENDLIST
    gcs.mission_request_int_send(*VEHICLE, 2, 0)  # skips 0 and 1
    h.deliver()
    (ack,) = of_type(h.replies(), "MISSION_ACK")
    assert ack.type == MAV_MISSION_ERROR and h.server.state == IDLE
    # an abandoned download times out
    gcs.mission_request_list_send(*VEHICLE, 0)
    h.deliver()
    h.advance(5.0)
    assert h.server.state == IDLE


def test_finished_download_without_final_ack_does_not_block_upload():
    h = Harness()
    upload(h, [wp(0)])
    gcs = h.gcs()
    gcs.mission_request_list_send(*VEHICLE, 0)
    gcs.mission_request_int_send(*VEHICLE, 0, 0)
    h.deliver()
    h.replies()  # the GCS's final ACK is lost
    assert upload(h, [wp(0), wp(1)]).type == MAV_MISSION_ACCEPTED


# -- fuzz: whatever arrives, nothing raises and the store stays valid -------------------

u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)
i32 = st.integers(-(2**31), 2**31 - 1)
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
small_seq = st.integers(0, 6)
target = st.sampled_from([(1, 1), (1, 0), (1, 190), (2, 1)])
mtype = st.sampled_from([0, 0, 0, 1, 2, 255, 9])
frame = st.sampled_from([0, 1, 2, 3, 5, 6, 10, 255])
command = st.sampled_from([16, 19, 20, 21, 22, 178, 206, 2000, 2001, 31, 177, 0, 65535])


def _msg(kind):
    def build(t, *rest):
        return (kind, (*t, *rest))

    return build


messages = st.one_of(
    st.builds(_msg("mission_count"), target, st.integers(0, 8), mtype),
    st.builds(_msg("mission_item_int"), target, small_seq, frame, command, u8, u8, f32, f32,
              f32, f32, i32, i32, f32, mtype),
    st.builds(_msg("mission_item"), target, small_seq, frame, command, u8, u8, f32, f32, f32,
              f32, f32, f32, f32, mtype),
    st.builds(_msg("mission_request_int"), target, small_seq, mtype),
    st.builds(_msg("mission_request"), target, small_seq, mtype),
    st.builds(_msg("mission_request_list"), target, mtype),
    st.builds(_msg("mission_ack"), target, u8, mtype),
    st.builds(_msg("mission_clear_all"), target, mtype),
    st.builds(_msg("mission_set_current"), target, u16),
)  # fmt: skip
senders = st.sampled_from([GCS, GCS, OTHER_GCS])
steps = st.lists(st.tuples(senders, messages, st.sampled_from([0.0, 0.1, 0.3, 6.0])),
                 max_size=40)  # fmt: skip


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps)
def test_random_messages_never_raise(seq_of_steps):
    h = Harness()
    h.store.replace(survey_mission(5))  # so downloads and set-current have something
    for sender, (kind, args), dt in seq_of_steps:
        getattr(h.gcs(sender), f"{kind}_send")(*args)
        h.deliver()
        h.advance(dt)
        for msg in h.replies():
            assert msg.get_type() != "BAD_DATA"
        store = h.store
        assert validate_mission(store.items) == (MAV_MISSION_ACCEPTED, -1)
        assert store.mission_id == mission_crc32(store.items)
        assert 0 <= store.current_seq < max(1, len(store.items))
        assert store.transfer_in_progress == (h.server.state == GETLIST)


@settings(max_examples=300, deadline=None)
@given(
    st.builds(MissionItem, st.integers(-2, 600), frame, command, u8, u8, f32, f32, f32, f32,
              st.integers(-(2**33), 2**33), st.integers(-(2**33), 2**33),
              st.floats(allow_nan=True, allow_infinity=True), mtype)
)  # fmt: skip
def test_validate_never_raises(item):
    store = MissionStore()
    code = store.validate(item)
    assert code in range(16)
    if code == MAV_MISSION_ACCEPTED and item.seq == 0:
        assert store.replace([item]) == mission_crc32([item])


_FIELDS = {
    "frame": frame, "command": command, "current": u8, "autocontinue": u8,
    "param1": f32, "param2": f32, "param3": f32, "param4": f32, "x": i32, "y": i32,
    "z": f32, "mission_type": mtype, "seq": small_seq,
}  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 9),
    st.sampled_from(sorted(_FIELDS)).flatmap(lambda f: st.tuples(st.just(f), _FIELDS[f])),
    st.booleans(),
    st.sets(st.integers(0, 30), max_size=6),
)
def test_mutated_upload_is_all_or_nothing(index, mutation, legacy, lost):
    """One field of one item set to a random value, some messages lost: the upload either
    installs exactly what was sent or fails with an ACK and leaves the old mission."""
    h = Harness()
    old = [wp(i, alt=50.0) for i in range(3)]
    h.store.replace(old)
    items = survey_mission()
    name, value = mutation
    items[index] = MissionItem(**{**items[index].__dict__, name: value})
    counter = {"n": 0}

    def drop(msg):
        counter["n"] += 1
        return counter["n"] in lost and msg.get_type() != "MISSION_COUNT"

    ack = upload(h, items, legacy=legacy, drop=drop)
    assert h.server.state == IDLE and not h.store.transfer_in_progress
    if ack.type == MAV_MISSION_ACCEPTED:
        assert len(h.store.items) == len(items)
        if not legacy:
            sent = [MissionItem(**{**i.__dict__, "param1": _f32(i.param1),
                                   "param2": _f32(i.param2), "param3": _f32(i.param3),
                                   "param4": _f32(i.param4), "z": _f32(i.z)})
                    for i in items]  # fmt: skip
            assert [key(i) for i in h.store.items] == [key(i) for i in sent]
    else:
        assert [key(i) for i in h.store.items] == [key(i) for i in old]


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]
