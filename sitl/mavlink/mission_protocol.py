"""The vehicle side of the MAVLink mission protocol, after PX4's ``MavlinkMissionManager``.

Source followed: PX4-Autopilot ``src/modules/mavlink/mavlink_mission.cpp`` and
``mavlink_mission.h`` (states IDLE / SENDLIST / GETLIST, 250 ms re-request, 5 s abort).
``MissionServer`` is transport-agnostic: the owner feeds it every received message through
``handle(msg, time_s)`` and calls ``tick(time_s)`` regularly (both in simulation time); it
answers through the pymavlink ``MAVLink`` object it was given (``mav``, which the owner may
reassign, e.g. after rebuilding a parser). One server per link; servers on several links
share one ``MissionStore``, whose transfer lock plays PX4's static ``_transfer_in_progress``.

Upload (GCS → vehicle), as PX4:
- MISSION_COUNT → MISSION_REQUEST_INT(0), then one request per received item; the item is
  requested again after 250 ms without it; after 5 s without any message from the partner
  the upload is abandoned with STATUSTEXT "Operation timeout" and no MISSION_ACK (PX4 sends
  none). The stored mission changes only when the last item arrived and every item passed
  ``MissionStore.validate``; then MISSION_ACK ACCEPTED. An item that fails gets a
  MISSION_ACK with its MAV_MISSION_RESULT and ends the upload; the stored mission is kept.
- An item with an unexpected seq is ignored (PX4); the re-request timer asks for the right
  one. After 10 such items in a row without progress the upload ends with MISSION_ACK
  INVALID_SEQUENCE (PX4 would loop). A duplicate of the last item after a successful
  upload is re-ACKed ACCEPTED.
- count 0 clears the mission (ACCEPTED); count above capacity → NO_SPACE. Fence and rally
  have capacity 0 here (the vehicle stores none): count 0 → ACCEPTED, else NO_SPACE.
- MISSION_COUNT from another system/component during a transfer, or while a transfer runs
  on another link → MISSION_ACK ERROR to that sender; the running transfer continues.
- The INT messages are used first; a GCS that sends legacy MISSION_ITEM switches the server
  to MISSION_REQUEST, and a MISSION_ACK UNSUPPORTED from the GCS toggles int/float (PX4).

Download (vehicle → GCS): MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT(seq) →
MISSION_ITEM_INT (legacy MISSION_REQUEST → MISSION_ITEM, lat/lon in degrees); the GCS's
MISSION_ACK ends it. Items come back exactly as stored (PX4 would rewrite frames 0/3 to
5/6 and zero some params; here a download equals the upload), with ``current`` set on the
store's current item. Fence and rally downloads report count 0.

MISSION_CLEAR_ALL → clear, MISSION_ACK ACCEPTED (with the request's mission_type).
MISSION_SET_CURRENT → the store's current item; no ACK (PX4). The owner then emits
MISSION_CURRENT: ``on_change(reason)`` is called and ``changed`` is set, with reason
"mission" (new or cleared mission) or "current" (current item set).

Messages not addressed to this vehicle (target_system / target_component, with component
0 or 190 MISSIONPLANNER accepted, as PX4's CHECK_SYSID_COMPID_MISSION) are ignored.

Departures from PX4, each to avoid a stall PX4 is known for, noted where they happen:
a MISSION_COUNT while the server is still at seq 0 of an upload from the same partner
restarts the upload with the new count; a finished download whose final ACK was lost does
not block a following upload, clear or list request; an empty download ends at once;
wrongly addressed or out-of-state requests answer MISSION_ACK ERROR where PX4 only logs;
every error ACK sent to the upload partner ends the upload (PX4 sometimes keeps waiting
for 5 s, refusing the GCS's retry meanwhile).
PX4 sends no ACK to a stray MISSION_REQUEST while idle (OSD quirk): kept.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any

from sitl.vehicle.mission_items import FRAME_MISSION, GLOBAL_FRAMES, MissionItem
from sitl.vehicle.mission_store import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_PARAM5_X,
    MAV_MISSION_INVALID_PARAM6_Y,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_UNSUPPORTED,
    MissionRejected,
    MissionStore,
    crc32_for_item,
)

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2
MAV_MISSION_TYPE_ALL = 255
MAV_COMP_ID_ALL = 0
MAV_COMP_ID_MISSIONPLANNER = 190
MAV_SEVERITY_CRITICAL = 2

#: PX4 ``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT``: re-request an item after 250 ms.
RETRY_TIMEOUT_S = 0.25
#: PX4 ``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT``: abandon a transfer after 5 s idle.
PROTOCOL_TIMEOUT_S = 5.0
#: Out-of-order items in a row (no progress) before an upload ends with INVALID_SEQUENCE.
MAX_WRONG_SEQ = 10

IDLE = "idle"
SENDLIST = "sendlist"  # download in progress (vehicle sends)
GETLIST = "getlist"  # upload in progress (vehicle receives)

MISSION_MESSAGES = frozenset(
    {"MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_REQUEST",
     "MISSION_REQUEST_INT", "MISSION_REQUEST_LIST", "MISSION_ACK", "MISSION_CLEAR_ALL",
     "MISSION_SET_CURRENT"}
)  # fmt: skip


def _accepts(method: Callable[..., Any], name: str) -> bool:
    try:
        return name in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


class MissionServer:
    """PX4's mission manager for one link. See the module docstring for the behaviour."""

    def __init__(
        self,
        store: MissionStore,
        mav: Any,
        *,
        on_change: Callable[[str], None] | None = None,
        statustext: bool = True,
    ) -> None:
        self.store = store
        self.mav = mav
        self.on_change = on_change
        self.statustext = statustext
        #: Set when the mission or its current item changed; the owner clears it.
        self.changed = False
        self._state = IDLE
        self._mission_type = MAV_MISSION_TYPE_MISSION
        self._int_mode = True
        self._partner: tuple[int, int] = (0, 0)
        self._transfer_seq = 0
        self._transfer_count = 0
        self._transfer_items: list[MissionItem] = []
        self._transfer_crc = 0
        self._wrong_seq = 0
        self._download_items: tuple[MissionItem, ...] = ()
        self._download_current = 0
        self._last_upload_accepted = False
        self._time_last_recv: float | None = None
        self._time_last_sent: float | None = None
        # pymavlink's bundled common.xml lacks the opaque_id fields; a dialect generated
        # from upstream XML has them, and then the mission id travels in them as in PX4.
        self._ack_opaque = _accepts(mav.mission_ack_send, "opaque_id")
        self._count_opaque = _accepts(mav.mission_count_send, "opaque_id")
        self._handlers: dict[str, Callable[[Any, float], None]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM": lambda m, t: self._on_item(m, t, is_int=False),
            "MISSION_ITEM_INT": lambda m, t: self._on_item(m, t, is_int=True),
            "MISSION_REQUEST": lambda m, t: self._on_request(m, t, is_int=False),
            "MISSION_REQUEST_INT": lambda m, t: self._on_request(m, t, is_int=True),
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
        }

    # -- public ---------------------------------------------------------------------

    @property
    def state(self) -> str:
        """``"idle"``, ``"getlist"`` (upload running) or ``"sendlist"`` (download running)."""
        return self._state

    @property
    def busy(self) -> bool:
        return self._state != IDLE

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self.mav.srcComponent)

    def handle(self, msg: Any, time_s: float) -> bool:
        """Process one received message; True if it was a mission-protocol message."""
        try:
            kind = msg.get_type()
        except AttributeError:
            return False
        handler = self._handlers.get(kind)
        if handler is None:
            return False
        handler(msg, float(time_s))
        return True

    def tick(self, time_s: float) -> None:
        """Run the timers: abandon an idle transfer after 5 s, re-request an item after 250 ms.

        The 5 s check comes first (PX4 checks it second), so a coarse tick still aborts.
        """
        t = float(time_s)
        if self._state == IDLE:
            self._time_last_recv = None
            self._time_last_sent = None
            return
        if self._time_last_recv is not None and t - self._time_last_recv >= PROTOCOL_TIMEOUT_S:
            self._status("Operation timeout")
            self._to_idle()
            return
        if (
            self._state == GETLIST
            and self._time_last_sent is not None
            and t - self._time_last_sent >= RETRY_TIMEOUT_S
        ):
            self._send_request(self._transfer_seq, t)

    def clear_changed(self) -> bool:
        """Return ``changed`` and reset it."""
        was, self.changed = self.changed, False
        return was

    # -- helpers --------------------------------------------------------------------

    def _addressed(self, msg: Any) -> bool:
        return msg.target_system == self.sysid and msg.target_component in (
            self.compid,
            MAV_COMP_ID_MISSIONPLANNER,
            MAV_COMP_ID_ALL,
        )

    @staticmethod
    def _sender(msg: Any) -> tuple[int, int]:
        return int(msg.get_srcSystem()), int(msg.get_srcComponent())

    def _notify(self, reason: str) -> None:
        self.changed = True
        if self.on_change is not None:
            self.on_change(reason)

    def _status(self, text: str) -> None:
        if self.statustext:
            self.mav.statustext_send(MAV_SEVERITY_CRITICAL, text.encode("ascii")[:50])

    def _ack(self, to: tuple[int, int], result: int, mission_type: int, opaque: int = 0) -> None:
        if self._ack_opaque:
            self.mav.mission_ack_send(to[0], to[1], result, mission_type, opaque_id=opaque)
        else:
            self.mav.mission_ack_send(to[0], to[1], result, mission_type)

    def _to_idle(self) -> None:
        self._state = IDLE
        self.store.release_transfer(self)

    def _drop_finished_download(self) -> None:
        # PX4 does this on MISSION_REQUEST_LIST only: all items went out, the GCS's final
        # ACK was lost. Done here for uploads and clears too, so they are not refused.
        if self._state == SENDLIST and self._transfer_seq >= self._transfer_count:
            self._to_idle()

    def _send_request(self, seq: int, t: float) -> None:
        sysid, compid = self._partner
        if self._int_mode:
            self.mav.mission_request_int_send(sysid, compid, seq, self._mission_type)
        else:
            self.mav.mission_request_send(sysid, compid, seq, self._mission_type)
        self._time_last_sent = t

    # -- upload ---------------------------------------------------------------------

    def _on_count(self, msg: Any, t: float) -> None:
        if not self._addressed(msg):
            return
        sender = self._sender(msg)
        self._drop_finished_download()
        if self._state == IDLE:
            self._time_last_recv = t
            self._start_upload(sender, msg.mission_type, msg.count, t)
        elif self._state == GETLIST:
            self._time_last_recv = t
            if sender != self._partner:
                self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            elif self._transfer_seq == 0:
                # PX4 re-requests item 0 ("our MISSION_REQUEST was lost"); here the upload
                # restarts with this count, which is the same unless the GCS started over.
                self._to_idle()
                self._start_upload(sender, msg.mission_type, msg.count, t)
            else:
                # PX4 refuses and keeps waiting for the old upload until it times out; the
                # GCS has evidently abandoned it, so it ends here and a retry can start.
                self._status("WPM: REJ. CMD: Busy")
                self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
                self._to_idle()
        else:
            self._status("WPM: IGN MISSION_COUNT: Busy")
            self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)

    def _start_upload(
        self, sender: tuple[int, int], mission_type: int, count: int, t: float
    ) -> None:
        if not self.store.acquire_transfer(self):  # an upload runs on another link
            self._ack(sender, MAV_MISSION_ERROR, mission_type)
            return
        self._partner = sender
        self._mission_type = mission_type
        self._last_upload_accepted = False
        capacity = self.store.capacity if mission_type == MAV_MISSION_TYPE_MISSION else 0
        if count > capacity:
            self._ack(sender, MAV_MISSION_NO_SPACE, mission_type)
            self._to_idle()
            return
        if count == 0:
            if mission_type == MAV_MISSION_TYPE_MISSION:
                self.store.clear()
                self._notify("mission")
            self._ack(sender, MAV_MISSION_ACCEPTED, mission_type)
            self._to_idle()
            return
        self._state = GETLIST
        self._transfer_seq = 0
        self._transfer_count = count
        self._transfer_items = []
        self._transfer_crc = 0
        self._wrong_seq = 0
        self._send_request(0, t)

    def _on_item(self, msg: Any, t: float, *, is_int: bool) -> None:
        if not self._addressed(msg):
            return
        self._int_mode = is_int  # PX4 follows whichever variant the GCS uses
        sender = self._sender(msg)
        if sender != self._partner:
            self._status("REJ. MIS ITEM: partner id mismatch")
            self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            return
        if msg.mission_type != self._mission_type:
            self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            if self._state == GETLIST:
                self._to_idle()  # PX4 stays and times out; the GCS has given up already
            return
        if self._state == IDLE:
            if self._last_upload_accepted and msg.seq + 1 == self._transfer_seq:
                # The GCS missed our final ACK and sent the last item again.
                self._ack(sender, MAV_MISSION_ACCEPTED, self._mission_type, self._transfer_crc)
            else:
                self._status("IGN MISSION_ITEM: No transfer")
                self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            return
        if self._state != GETLIST:
            self._status("IGN MISSION_ITEM: Busy")
            self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            return
        self._time_last_recv = t
        if msg.seq != self._transfer_seq:
            # PX4 ignores it; the 250 ms timer requests the expected item again. PX4 would
            # do so forever for a GCS that keeps sending the wrong seq; here it gives up.
            self._wrong_seq += 1
            if self._wrong_seq >= MAX_WRONG_SEQ:
                self._ack(sender, MAV_MISSION_INVALID_SEQUENCE, self._mission_type)
                self._to_idle()
            return
        self._wrong_seq = 0

        item, code = _decode_item(msg, is_int)
        if item is not None:
            code = self.store.validate(item, expected_seq=self._transfer_seq)
        if item is None or code != MAV_MISSION_ACCEPTED:
            self._status("IGN MISSION_ITEM: Invalid item")
            self._ack(sender, code, self._mission_type)
            self._to_idle()
            return
        self._transfer_items.append(item)
        self._transfer_crc = crc32_for_item(item, self._transfer_crc)
        self._transfer_seq += 1
        if self._transfer_seq < self._transfer_count:
            self._send_request(self._transfer_seq, t)
        else:
            self._commit()

    def _commit(self) -> None:
        new = tuple(self._transfer_items)
        self._transfer_items = []
        # PX4 updates the active mission only if the CRC changed, so re-sending the same
        # mission keeps the current item.
        if self._transfer_crc != self.store.mission_id or len(new) != len(self.store):
            try:
                self.store.replace(new)
            except MissionRejected as exc:  # cannot happen: every item validated
                self._ack(self._partner, exc.result, self._mission_type)
                self._to_idle()
                return
            self._notify("mission")
        self._to_idle()
        self._last_upload_accepted = True
        self._ack(self._partner, MAV_MISSION_ACCEPTED, self._mission_type, self._transfer_crc)

    # -- download -------------------------------------------------------------------

    def _on_request_list(self, msg: Any, t: float) -> None:
        if not self._addressed(msg):
            return
        sender = self._sender(msg)
        mission_type = msg.mission_type
        self._drop_finished_download()
        restart = (
            self._state == SENDLIST
            and mission_type == self._mission_type
            and sender == self._partner
        )
        if self._state != IDLE and not restart:
            self._status("Mission download request ignored, already active")
            self._ack(sender, MAV_MISSION_ERROR, mission_type)
            return
        self._time_last_recv = t
        self._state = SENDLIST
        self._mission_type = mission_type
        self._partner = sender
        self._transfer_seq = 0
        self._last_upload_accepted = False
        if mission_type == MAV_MISSION_TYPE_MISSION:
            self._download_items = self.store.items
            self._download_current = self.store.current_seq
            crc = self.store.mission_id
        else:  # no fence or rally points stored
            self._download_items = ()
            self._download_current = 0
            crc = 0
        self._transfer_count = len(self._download_items)
        if self._count_opaque:
            self.mav.mission_count_send(
                sender[0], sender[1], self._transfer_count, mission_type, opaque_id=crc
            )
        else:
            self.mav.mission_count_send(sender[0], sender[1], self._transfer_count, mission_type)
        if self._transfer_count == 0:
            self._to_idle()  # PX4 waits for the GCS's ACK; nothing is left to send

    def _on_request(self, msg: Any, t: float, *, is_int: bool) -> None:
        if not self._addressed(msg):
            return
        if self._state == IDLE:
            return  # PX4 ignores this silently (some OSDs poll it)
        self._int_mode = is_int
        sender = self._sender(msg)
        if sender != self._partner:
            self._status("WPM: REJ. CMD: partner id mismatch")
            self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            return
        if self._state != SENDLIST:
            self._status("WPM: REJ. CMD: Busy")  # PX4 sends no ACK to its upload partner
            return
        if msg.mission_type != self._mission_type:
            self._ack(sender, MAV_MISSION_ERROR, msg.mission_type)
            return
        self._time_last_recv = t
        seq = msg.seq
        if seq == self._transfer_seq and self._transfer_seq < self._transfer_count:
            self._transfer_seq += 1
        elif seq != self._transfer_seq - 1:  # neither the next item nor the last one again
            self._status("WPM: REJ. CMD: Req. WP was unexpected")
            self._to_idle()
            self._ack(sender, MAV_MISSION_ERROR, self._mission_type)
            return
        if seq >= len(self._download_items):
            self._to_idle()
            self._ack(sender, MAV_MISSION_ERROR, self._mission_type)
            return
        self._send_item(seq)

    def _send_item(self, seq: int) -> None:
        item = self._download_items[seq]
        sysid, compid = self._partner
        current = 1 if seq == self._download_current else 0
        if self._int_mode:
            self.mav.mission_item_int_send(
                sysid, compid, seq, item.frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
                self._mission_type,
            )  # fmt: skip
        else:
            scale = 1e-7 if item.frame in GLOBAL_FRAMES else 1.0
            self.mav.mission_item_send(
                sysid, compid, seq, item.frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x * scale,
                item.y * scale, item.z, self._mission_type,
            )  # fmt: skip

    def _on_ack(self, msg: Any, t: float) -> None:
        if not self._addressed(msg) or self._sender(msg) != self._partner:
            return
        if self._state == SENDLIST and msg.mission_type == self._mission_type:
            self._time_last_recv = t
            self._to_idle()  # whatever the GCS says, the download is over
        elif self._state == GETLIST:
            if msg.type == MAV_MISSION_UNSUPPORTED:  # the GCS wants the other variant
                self._int_mode = not self._int_mode
                self._send_request(self._transfer_seq, t)
            elif msg.type == MAV_MISSION_OPERATION_CANCELLED:
                self._to_idle()

    # -- clear / set current --------------------------------------------------------

    def _on_clear_all(self, msg: Any, t: float) -> None:
        if not self._addressed(msg):
            return
        sender = self._sender(msg)
        mission_type = msg.mission_type
        self._drop_finished_download()
        if self._state != IDLE:
            self._status("WPM: IGN CLEAR CMD: Busy")  # PX4 sends no ACK here
            self._ack(sender, MAV_MISSION_ERROR, mission_type)
            return
        self._time_last_recv = t
        if mission_type in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
            self.store.clear()
            self._notify("mission")
        elif mission_type not in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
            self._ack(sender, MAV_MISSION_ERROR, mission_type)  # PX4 logs and ACCEPTs
            return
        self._last_upload_accepted = False
        self._ack(sender, MAV_MISSION_ACCEPTED, mission_type)

    def _on_set_current(self, msg: Any, t: float) -> None:
        if not self._addressed(msg):
            return
        if self._state != IDLE:
            self._status("WPM: IGN WP CURR CMD: Busy")
            return
        self._time_last_recv = t
        if self.store.set_current(msg.seq):
            self._notify("current")
        else:
            self._status("WPM: WP CURR CMD: Not in list")


def _decode_item(msg: Any, is_int: bool) -> tuple[MissionItem | None, int]:
    """A MissionItem from MISSION_ITEM(_INT), or ``(None, result)`` if x/y cannot be stored.

    MISSION_ITEM carries lat/lon in degrees as float32 in the global frames; they become
    degE7 like MISSION_ITEM_INT's. In the MISSION frame x/y are param5/6 verbatim (PX4
    rounds them when it answers with the INT variant); NaN there means "unused" and is 0.
    """
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1.0
        fx, fy = float(msg.x), float(msg.y)
        if msg.frame == FRAME_MISSION:
            fx = 0.0 if math.isnan(fx) else fx
            fy = 0.0 if math.isnan(fy) else fy
        if not math.isfinite(fx):
            return None, MAV_MISSION_INVALID_PARAM5_X
        if not math.isfinite(fy):
            return None, MAV_MISSION_INVALID_PARAM6_Y
        x, y = round(fx * scale), round(fy * scale)
    item = MissionItem(
        seq=int(msg.seq),
        frame=int(msg.frame),
        command=int(msg.command),
        current=int(msg.current),
        autocontinue=int(msg.autocontinue),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=x,
        y=y,
        z=float(msg.z),
        mission_type=int(msg.mission_type),
    )
    return item, MAV_MISSION_ACCEPTED
