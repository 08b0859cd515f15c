"""The client side of the MAVLink mission protocol, and the commands that start a mission.

Pure logic over an injectable ``MavlinkTransport`` (a pymavlink link in
``mission.vehicle_link``, or an in-memory simulated vehicle in tests); time comes from the
transport's clock. Only the INT messages and mission_type MISSION are used, as MAVSDK
(``src/mavsdk/core/mavlink_mission_transfer_client.cpp``).

Robustness to loss (reliability.md §6): MAVSDK's 0.5 s × 5 retries fail a 20-item upload
about 5 % of the time at 20 % loss in both directions. Here:

- every message the client must repeat (MISSION_COUNT, MISSION_REQUEST_LIST,
  MISSION_REQUEST_INT, MISSION_CLEAR_ALL, COMMAND_LONG) is re-sent every retransmission
  timeout (RTO) until ``patience_s`` passed without its answer. The RTO adapts to the
  measured round trip (RFC 6298's estimator with Karn's rule, bounded by
  ``min_timeout_s``..``timeout_s``), so a fast link retries fast and a slow one is not
  flooded;
- an upload is driven by the vehicle's requests (PX4 re-requests an item after 250 ms,
  ``mavlink_mission.h``). The client answers each request and keeps up to ``window`` items
  in flight ahead of it: PX4 takes an unrequested item if its seq is the one expected, and
  ignores it otherwise (``handle_mission_item_both``), so a window of a few items cuts the
  round trips of a 500-item upload without breaking the protocol. A repeated request is
  answered again; the final MISSION_ACK, if lost, is asked for again by re-sending the last
  item (PX4 re-acknowledges a duplicate of the last item);
- a failed transfer is tried again as a whole (``attempts``) unless the vehicle refused
  the mission for a reason a retry cannot change (an invalid item, no space). An upload
  is all-or-nothing on the vehicle (PX4 writes the inactive dataman bank and switches only
  when complete), so a retry never leaves half a mission behind.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from sitl.vehicle.mission_items import MISSION_TYPE_MISSION, MissionItem

M = mavlink2

# MAV_CMD values (common.xml).
CMD_DO_SET_MODE = 176
CMD_DO_SET_MISSION_CURRENT = 224
CMD_MISSION_START = 300
CMD_COMPONENT_ARM_DISARM = 400
# PX4 custom mode AUTO.MISSION (px4_custom_mode.h): main mode AUTO 4, sub mode MISSION 4.
PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_MISSION = 4
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_OPERATION_CANCELLED = 15
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_IN_PROGRESS = 5

#: Vehicle answers after which retrying the whole transfer can help: a busy or confused
#: vehicle, or a sequence broken by loss. Every other MISSION_ACK code names the mission.
_RETRYABLE_ACKS = frozenset(
    {MAV_MISSION_ERROR, MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_OPERATION_CANCELLED}
)
#: MAVSDK waits 3 s per IN_PROGRESS ack (mavlink_command_sender.cpp).
_IN_PROGRESS_WAIT_S = 3.0
_INT32 = (-(2**31), 2**31 - 1)
#: Timer slack: a wait that ends a rounding error early has still ended.
_EPS_S = 1e-6


def mission_result_name(code: int) -> str:
    """``MAV_MISSION_RESULT`` code → its name, e.g. 4 → ``"MAV_MISSION_NO_SPACE"``."""
    entry = M.enums["MAV_MISSION_RESULT"].get(int(code))
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {code}"


def command_result_name(code: int) -> str:
    """``MAV_RESULT`` code → its name, e.g. 1 → ``"MAV_RESULT_TEMPORARILY_REJECTED"``."""
    entry = M.enums["MAV_RESULT"].get(int(code))
    return entry.name if entry is not None else f"MAV_RESULT {code}"


# -- errors ---------------------------------------------------------------------------------


class TransferError(Exception):
    """A mission transfer or command that did not complete; the message says why."""


class TransferTimeout(TransferError):
    """The vehicle stopped answering (after every retry)."""


class MissionRejectedByVehicle(TransferError):
    """The vehicle answered MISSION_ACK with an error; ``code`` is the MAV_MISSION_RESULT."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = int(code)

    @property
    def code_name(self) -> str:
        return mission_result_name(self.code)

    @property
    def retryable(self) -> bool:
        return self.code in _RETRYABLE_ACKS


class CommandRejected(TransferError):
    """COMMAND_ACK with a result other than ACCEPTED; ``result`` is the MAV_RESULT."""

    def __init__(self, command: int, result: int, message: str) -> None:
        super().__init__(message)
        self.command = int(command)
        self.result = int(result)


# -- transport and policy -------------------------------------------------------------------


class MavlinkTransport(Protocol):
    """What the protocol logic needs of a link to one vehicle component."""

    @property
    def source_system(self) -> int: ...
    @property
    def source_component(self) -> int: ...
    @property
    def target_system(self) -> int: ...
    @property
    def target_component(self) -> int: ...

    def send(self, message: Any) -> None:
        """Send one pymavlink message (MAVLink 2)."""
        ...

    def receive(self, timeout_s: float) -> Any | None:
        """The next message from anyone, or None once ``timeout_s`` passed without one."""
        ...

    def now(self) -> float:
        """The link's clock in seconds (monotonic; simulated for in-memory links)."""
        ...


@dataclass(frozen=True)
class RetryPolicy:
    """Timeouts and retries of every exchange (see the module docstring).

    ``timeout_s`` is the first and the longest retransmission timeout (MAVSDK's 0.5 s),
    ``min_timeout_s`` the shortest the round-trip estimate may bring it to; a message is
    given up when ``patience_s`` passed without its answer (PX4 drops a transfer after 5 s
    of silence); a whole transfer is tried ``attempts`` times; ``window`` upload items may
    be in flight ahead of the vehicle's request (1 = strict request/answer).
    """

    timeout_s: float = 0.5
    min_timeout_s: float = 0.02
    patience_s: float = 5.0
    attempts: int = 3
    window: int = 4
    #: A request for an item sent less than this long ago is taken as the pipeline catching
    #: up, not as a retry (PX4's own re-request comes after 250 ms).
    fresh_s: float = 0.05
    #: Pause between whole-transfer attempts, so stale answers drain.
    settle_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("timeout_s", "min_timeout_s", "patience_s", "fresh_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"RetryPolicy.{name} must be a finite number > 0, got {value!r}")
        if self.min_timeout_s > self.timeout_s:
            raise ValueError(
                f"RetryPolicy.min_timeout_s ({self.min_timeout_s}) exceeds timeout_s "
                f"({self.timeout_s})"
            )
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ValueError(f"RetryPolicy.settle_s must be >= 0, got {self.settle_s!r}")
        if self.attempts < 1:
            raise ValueError(f"RetryPolicy.attempts must be >= 1, got {self.attempts}")
        if not 1 <= self.window <= 8:
            # PX4-style servers give up after ~10 out-of-sequence items without progress.
            raise ValueError(f"RetryPolicy.window must be 1..8, got {self.window}")


DEFAULT_POLICY = RetryPolicy()


@dataclass
class TransferStats:
    """What one operation cost: messages sent, re-sent, attempts, and its duration."""

    sent: int = 0
    resent: int = 0
    attempts: int = 0
    elapsed_s: float = 0.0
    rtt_s: float | None = None


@dataclass
class _Rto:
    """RFC 6298 retransmission timeout, bounded to the policy's range."""

    policy: RetryPolicy
    srtt: float | None = None
    rttvar: float = 0.0
    value: float = field(init=False)

    def __post_init__(self) -> None:
        self.value = self.policy.timeout_s

    def sample(self, rtt_s: float) -> None:
        rtt = max(rtt_s, 0.0)
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt
        raw = self.srtt + 4.0 * self.rttvar
        self.value = min(max(raw, self.policy.min_timeout_s), self.policy.timeout_s)


# -- message plumbing -----------------------------------------------------------------------


class _Session:
    """One operation on one link: filtering, counting, the clock and the RTO."""

    def __init__(self, link: MavlinkTransport, policy: RetryPolicy, deadline: float | None):
        self.link = link
        self.policy = policy
        self.rto = _Rto(policy)
        self.stats = TransferStats()
        self.started = link.now()
        self.deadline = deadline

    @property
    def target(self) -> tuple[int, int]:
        return self.link.target_system, self.link.target_component

    def now(self) -> float:
        return self.link.now()

    def send(self, message: Any, *, resend: bool = False) -> None:
        self.link.send(message)
        self.stats.sent += 1
        self.stats.resent += int(resend)

    def check_deadline(self, what: str) -> None:
        if self.deadline is not None and self.now() + _EPS_S >= self.deadline:
            total = self.deadline - self.started
            raise TransferTimeout(f"{what}: gave up after the {total:g} s timeout")

    def receive_until(self, until: float) -> Any | None:
        """The next message from the vehicle addressed to us, or None at ``until``."""
        if self.deadline is not None:
            until = min(until, self.deadline)
        while True:
            remaining = until - self.now()
            if remaining <= _EPS_S:
                return None
            message = self.link.receive(remaining)
            if message is None:
                return None
            if self._ours(message):
                return message

    def _ours(self, message: Any) -> bool:
        try:
            if (message.get_srcSystem(), message.get_srcComponent()) != self.target:
                return False
        except AttributeError:
            return False
        target_system = getattr(message, "target_system", 0)
        target_component = getattr(message, "target_component", 0)
        return target_system in (0, self.link.source_system) and target_component in (
            0,
            self.link.source_component,
        )

    def finish(self) -> TransferStats:
        self.stats.elapsed_s = self.now() - self.started
        self.stats.rtt_s = self.rto.srtt
        return self.stats


def _exchange(
    session: _Session,
    build: Callable[[], Any],
    answer: Callable[[Any], Any | None],
    what: str,
) -> Any:
    """Send ``build()`` and re-send it every RTO until ``answer(msg)`` returns non-None.

    ``answer`` may raise to end the exchange. Gives up after ``patience_s`` of no answer.
    """
    first = session.now()
    session.send(build())
    last_tx, resent = first, False
    while True:
        session.check_deadline(what)
        now = session.now()
        if now + _EPS_S - first >= session.policy.patience_s:
            raise TransferTimeout(
                f"{what}: no answer from vehicle {session.target[0]} within "
                f"{session.policy.patience_s:g} s ({session.stats.resent} re-sends)"
            )
        retx_at = min(last_tx + session.rto.value, first + session.policy.patience_s)
        message = session.receive_until(retx_at)
        if message is None:
            now = session.now() + _EPS_S
            if now >= retx_at and now - first < session.policy.patience_s:
                session.send(build(), resend=True)
                last_tx, resent = session.now(), True
            continue
        result = answer(message)
        if result is not None:
            if not resent:  # Karn: time only exchanges that were not repeated
                session.rto.sample(session.now() - first)
            return result


def _mission_ack_error(message: Any, what: str) -> MissionRejectedByVehicle:
    name = mission_result_name(message.type)
    return MissionRejectedByVehicle(message.type, f"{what}: vehicle answered {name}")


# -- items ----------------------------------------------------------------------------------


def _f32(value: float) -> float:
    try:
        return float(struct.unpack("<f", struct.pack("<f", value))[0])
    except OverflowError:
        return math.copysign(math.inf, value)


def on_the_wire(item: MissionItem) -> MissionItem:
    """``item`` as MISSION_ITEM_INT carries it: params and z rounded to float32."""
    return replace(
        item,
        param1=_f32(item.param1),
        param2=_f32(item.param2),
        param3=_f32(item.param3),
        param4=_f32(item.param4),
        z=_f32(item.z),
    )


def _key(item: MissionItem, with_current: bool) -> tuple[object, ...]:
    w = on_the_wire(item)
    values: tuple[object, ...] = (
        w.seq, w.frame, w.command, w.autocontinue, w.param1, w.param2, w.param3, w.param4,
        w.x, w.y, w.z, w.mission_type, w.current if with_current else 0,
    )  # fmt: skip
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in values)


def same_mission(
    a: Sequence[MissionItem], b: Sequence[MissionItem], *, with_current: bool = False
) -> bool:
    """True if ``a`` and ``b`` are the same mission as sent over MAVLink: float32 params,
    NaN equal to NaN; ``current`` is compared only if asked (the vehicle moves it)."""
    return len(a) == len(b) and all(
        _key(x, with_current) == _key(y, with_current) for x, y in zip(a, b, strict=True)
    )


def _check_items(items: Sequence[MissionItem]) -> None:
    if len(items) > 65535:
        raise TransferError(f"mission has {len(items)} items; MISSION_COUNT carries at most 65535")
    for index, item in enumerate(items):
        if item.seq != index:
            raise TransferError(f"mission item {index} has seq {item.seq}; items must be 0..n-1")
        if item.mission_type != MISSION_TYPE_MISSION:
            raise TransferError(
                f"mission item {index} has mission_type {item.mission_type}; only MISSION (0)"
            )
        for name in ("x", "y"):
            value = getattr(item, name)
            if not _INT32[0] <= value <= _INT32[1]:
                raise TransferError(f"mission item {index}: {name}={value} is not an int32")
        for name in ("frame", "autocontinue", "current"):
            if not 0 <= getattr(item, name) <= 255:
                raise TransferError(
                    f"mission item {index}: {name}={getattr(item, name)} not 0..255"
                )
        if not 0 <= item.command <= 65535:
            raise TransferError(f"mission item {index}: command={item.command} not 0..65535")


def _item_message(session: _Session, item: MissionItem) -> Any:
    return M.MAVLink_mission_item_int_message(
        *session.target, item.seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
        MISSION_TYPE_MISSION,
    )  # fmt: skip


def _item_from_message(message: Any) -> MissionItem:
    return MissionItem(
        seq=int(message.seq),
        frame=int(message.frame),
        command=int(message.command),
        current=int(message.current),
        autocontinue=int(message.autocontinue),
        param1=float(message.param1),
        param2=float(message.param2),
        param3=float(message.param3),
        param4=float(message.param4),
        x=int(message.x),
        y=int(message.y),
        z=float(message.z),
        mission_type=int(message.mission_type),
    )


# -- whole-transfer retries -----------------------------------------------------------------


def _with_attempts(
    session: _Session, what: str, attempt: Callable[[], Any], on_abandon: Callable[[], None]
) -> Any:
    last: TransferError | None = None
    for number in range(1, session.policy.attempts + 1):
        session.stats.attempts = number
        try:
            return attempt()
        except MissionRejectedByVehicle as exc:
            if not exc.retryable:
                raise
            last = exc
        except TransferTimeout as exc:
            last = exc
            if session.deadline is not None and session.now() >= session.deadline:
                break
        on_abandon()
        _drain(session, session.policy.settle_s)
    assert last is not None
    attempts = session.stats.attempts
    raise type(last)(
        *((last.code,) if isinstance(last, MissionRejectedByVehicle) else ()),
        f"{last} (after {attempts} attempt{'s' if attempts > 1 else ''})",
    )


def _drain(session: _Session, duration_s: float) -> None:
    end = session.now() + duration_s
    while session.receive_until(end) is not None:
        pass


# -- upload ---------------------------------------------------------------------------------


@dataclass
class UploadReport:
    items: int
    stats: TransferStats


def upload_mission(
    link: MavlinkTransport,
    items: Sequence[MissionItem],
    *,
    policy: RetryPolicy = DEFAULT_POLICY,
    timeout_s: float | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> UploadReport:
    """Upload ``items`` (seq 0..n-1, mission_type MISSION) to the vehicle.

    Returns when the vehicle acknowledged the whole mission. Raises
    ``MissionRejectedByVehicle`` (the vehicle's MISSION_ACK code by name) or
    ``TransferTimeout``; in both cases the vehicle keeps the mission it had before.
    ``timeout_s`` bounds the whole operation; ``on_progress(items_acknowledged, total)``
    is called as the vehicle asks for items.
    """
    _check_items(items)
    session = _Session(link, policy, None if timeout_s is None else link.now() + timeout_s)

    def cancel() -> None:
        # PX4 ends a running upload on MISSION_ACK OPERATION_CANCELLED from its partner.
        session.send(
            M.MAVLink_mission_ack_message(
                *session.target, MAV_MISSION_OPERATION_CANCELLED, MISSION_TYPE_MISSION
            )
        )

    _with_attempts(
        session,
        "upload",
        lambda: _upload_attempt(session, items, on_progress),
        cancel,
    )
    return UploadReport(len(items), session.finish())


def _upload_attempt(
    session: _Session,
    items: Sequence[MissionItem],
    on_progress: Callable[[int, int], None] | None,
) -> None:
    n = len(items)
    policy = session.policy
    what = f"upload of {n} items"

    def count_message() -> Any:
        return M.MAVLink_mission_count_message(*session.target, n, MISSION_TYPE_MISSION)

    def first_answer(message: Any) -> Any | None:
        kind = message.get_type()
        if kind == "MISSION_ACK" and getattr(message, "mission_type", 0) == MISSION_TYPE_MISSION:
            if message.type != MAV_MISSION_ACCEPTED:
                raise _mission_ack_error(message, what)
            return message if n == 0 else None  # else: a stale ACK of an earlier upload
        if kind == "MISSION_REQUEST_INT" and message.seq == 0 and n > 0:
            return message
        if kind == "MISSION_REQUEST":
            _refuse_legacy(session)
        return None

    _exchange(session, count_message, first_answer, f"{what}: MISSION_COUNT")
    if n == 0:
        return

    sent_at: dict[int, float] = {}
    asked: dict[int, int] = {}  # requests received per seq
    top = -1  # highest seq sent
    acknowledged = 0

    def send_item(seq: int) -> None:
        nonlocal top
        session.send(_item_message(session, items[seq]), resend=seq in sent_at)
        sent_at[seq] = session.now()
        top = max(top, seq)

    def on_request(seq: int) -> None:
        nonlocal acknowledged
        if seq >= n:
            raise MissionRejectedByVehicle(
                MAV_MISSION_INVALID_SEQUENCE, f"{what}: vehicle asked for item {seq}"
            )
        nonlocal top
        asked[seq] = asked.get(seq, 0) + 1
        if asked[seq] > 1:
            # A re-request: the item was lost, and the vehicle ignored whatever followed it.
            # Only this one goes again (more would count as out-of-sequence against us);
            # the window refills from the next request.
            send_item(seq)
            top = seq
        else:
            if seq > top or session.now() - sent_at.get(seq, -math.inf) >= policy.fresh_s:
                send_item(seq)
            while top < min(n - 1, seq + policy.window - 1):
                send_item(top + 1)
        if seq > acknowledged:
            acknowledged = seq
            if on_progress is not None:
                on_progress(seq, n)

    on_request(0)
    last_heard = session.now()
    last_final_tx: float | None = None
    while True:
        session.check_deadline(what)
        now = session.now()
        if now + _EPS_S - last_heard >= policy.patience_s:
            raise TransferTimeout(
                f"{what}: vehicle {session.target[0]} went silent after asking for item "
                f"{acknowledged} (no message for {policy.patience_s:g} s)"
            )
        wake = last_heard + policy.patience_s
        if top == n - 1:
            # Every item is out; if the vehicle is silent its ACK may be lost: the last
            # item again makes PX4 acknowledge once more.
            since = max(last_heard, last_final_tx or last_heard, sent_at[n - 1])
            resend_at = since + policy.timeout_s
            if now + _EPS_S >= resend_at:
                send_item(n - 1)
                last_final_tx = session.now()
                continue
            wake = min(wake, resend_at)
        message = session.receive_until(wake)
        if message is None:
            continue
        kind = message.get_type()
        if kind == "MISSION_REQUEST_INT" and message.mission_type == MISSION_TYPE_MISSION:
            last_heard = session.now()
            on_request(int(message.seq))
        elif kind == "MISSION_ACK" and message.mission_type == MISSION_TYPE_MISSION:
            last_heard = session.now()
            if message.type == MAV_MISSION_ACCEPTED:
                if n - 1 in sent_at:  # the vehicle cannot have finished before
                    if on_progress is not None:
                        on_progress(n, n)
                    return
            else:
                raise _mission_ack_error(message, what)
        elif kind == "MISSION_REQUEST":
            last_heard = session.now()
            _refuse_legacy(session)


def _refuse_legacy(session: _Session) -> None:
    # MAVSDK answers a legacy MISSION_REQUEST with UNSUPPORTED; PX4 then switches to INT.
    session.send(
        M.MAVLink_mission_ack_message(
            *session.target, MAV_MISSION_UNSUPPORTED, MISSION_TYPE_MISSION
        )
    )


# -- download -------------------------------------------------------------------------------


def download_mission(
    link: MavlinkTransport,
    *,
    policy: RetryPolicy = DEFAULT_POLICY,
    timeout_s: float | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    stats: TransferStats | None = None,
) -> list[MissionItem]:
    """The vehicle's mission, item for item (``current`` marks the vehicle's current item).

    Raises ``TransferTimeout`` or ``MissionRejectedByVehicle``. ``timeout_s`` bounds the
    whole operation; ``stats``, if given, is filled in.
    """
    session = _Session(link, policy, None if timeout_s is None else link.now() + timeout_s)

    def cancel() -> None:
        session.send(
            M.MAVLink_mission_ack_message(
                *session.target, MAV_MISSION_OPERATION_CANCELLED, MISSION_TYPE_MISSION
            )
        )

    items: list[MissionItem] = _with_attempts(
        session, "download", lambda: _download_attempt(session, on_progress), cancel
    )
    if stats is not None:
        finished = session.finish()
        for name in ("sent", "resent", "attempts", "elapsed_s", "rtt_s"):
            setattr(stats, name, getattr(finished, name))
    return items


def _download_attempt(
    session: _Session, on_progress: Callable[[int, int], None] | None
) -> list[MissionItem]:
    what = "download"

    def list_message() -> Any:
        return M.MAVLink_mission_request_list_message(*session.target, MISSION_TYPE_MISSION)

    def count_answer(message: Any) -> Any | None:
        kind = message.get_type()
        if getattr(message, "mission_type", 0) != MISSION_TYPE_MISSION:
            return None
        if kind == "MISSION_COUNT":
            return message
        if kind == "MISSION_ACK" and message.type != MAV_MISSION_ACCEPTED:
            raise _mission_ack_error(message, f"{what}: MISSION_REQUEST_LIST")
        return None

    count = int(
        _exchange(session, list_message, count_answer, f"{what}: MISSION_REQUEST_LIST").count
    )
    items: list[MissionItem] = []
    for seq in range(count):

        def request(seq: int = seq) -> Any:
            return M.MAVLink_mission_request_int_message(*session.target, seq, MISSION_TYPE_MISSION)

        def item_answer(message: Any, seq: int = seq) -> Any | None:
            kind = message.get_type()
            if getattr(message, "mission_type", 0) != MISSION_TYPE_MISSION:
                return None
            if kind == "MISSION_ITEM_INT" and message.seq == seq:
                return message
            if kind == "MISSION_ACK" and message.type != MAV_MISSION_ACCEPTED:
                raise _mission_ack_error(message, f"{what} of item {seq}/{count}")
            return None

        message = _exchange(session, request, item_answer, f"{what} of item {seq}/{count}")
        items.append(_item_from_message(message))
        if on_progress is not None:
            on_progress(seq + 1, count)
    # The final ACK ends the vehicle's transfer; if it is lost the vehicle times out or
    # drops the finished transfer on the next request (PX4), so it is sent only once.
    session.send(
        M.MAVLink_mission_ack_message(*session.target, MAV_MISSION_ACCEPTED, MISSION_TYPE_MISSION)
    )
    return items


# -- clear, set current, commands -----------------------------------------------------------


def clear_mission(
    link: MavlinkTransport, *, policy: RetryPolicy = DEFAULT_POLICY, timeout_s: float | None = None
) -> TransferStats:
    """MISSION_CLEAR_ALL for the MISSION type, repeated until the vehicle's MISSION_ACK."""
    session = _Session(link, policy, None if timeout_s is None else link.now() + timeout_s)

    def clear_message() -> Any:
        return M.MAVLink_mission_clear_all_message(*session.target, MISSION_TYPE_MISSION)

    def ack(message: Any) -> Any | None:
        if message.get_type() != "MISSION_ACK" or message.mission_type != MISSION_TYPE_MISSION:
            return None
        if message.type != MAV_MISSION_ACCEPTED:
            raise _mission_ack_error(message, "clear")
        return message

    def attempt() -> None:
        _exchange(session, clear_message, ack, "clear: MISSION_CLEAR_ALL")

    _with_attempts(session, "clear", attempt, lambda: None)
    return session.finish()


def send_command(
    link: MavlinkTransport,
    command: int,
    params: Sequence[float] = (),
    *,
    policy: RetryPolicy = DEFAULT_POLICY,
    timeout_s: float | None = None,
) -> int:
    """COMMAND_LONG ``command`` (unset params NaN, as MAVSDK for PX4) until its COMMAND_ACK.

    Re-sent every RTO with ``confirmation`` counting up (common.xml); IN_PROGRESS extends
    the wait by 3 s (MAVSDK). Returns MAV_RESULT_ACCEPTED or raises ``CommandRejected``
    (the result by name) or ``TransferTimeout``.
    """
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG has 7 params, got {len(params)}")
    values = [float(p) for p in params] + [math.nan] * (7 - len(params))
    session = _Session(link, policy, None if timeout_s is None else link.now() + timeout_s)
    name = M.enums["MAV_CMD"][command].name if command in M.enums["MAV_CMD"] else str(command)
    confirmation = 0

    def build() -> Any:
        nonlocal confirmation
        message = M.MAVLink_command_long_message(
            *session.target, command, min(confirmation, 255), *values
        )
        confirmation += 1
        return message

    first = session.now()
    session.send(build())
    last_tx = first
    patience_end = first + policy.patience_s
    while True:
        session.check_deadline(f"command {name}")
        now = session.now()
        if now + _EPS_S >= patience_end:
            raise TransferTimeout(
                f"command {name}: no COMMAND_ACK from vehicle {session.target[0]} within "
                f"{policy.patience_s:g} s"
            )
        retx_at = min(last_tx + session.rto.value, patience_end)
        message = session.receive_until(retx_at)
        if message is None:
            now = session.now() + _EPS_S
            if now >= retx_at and now < patience_end:
                session.send(build(), resend=True)
                last_tx = session.now()
            continue
        if message.get_type() != "COMMAND_ACK" or message.command != command:
            continue
        if message.result == MAV_RESULT_IN_PROGRESS:
            patience_end = max(patience_end, session.now() + _IN_PROGRESS_WAIT_S)
            last_tx = session.now() + _IN_PROGRESS_WAIT_S  # do not repeat while it works
            continue
        if message.result != MAV_RESULT_ACCEPTED:
            raise CommandRejected(
                command,
                message.result,
                f"command {name}: vehicle answered {command_result_name(message.result)}",
            )
        return MAV_RESULT_ACCEPTED


def start_mission(
    link: MavlinkTransport,
    *,
    method: str = "mode",
    policy: RetryPolicy = DEFAULT_POLICY,
    timeout_s: float | None = None,
) -> None:
    """Start the uploaded mission: ``"mode"`` switches to AUTO.MISSION with DO_SET_MODE
    (MAVSDK ``start_mission``), ``"command"`` sends MAV_CMD_MISSION_START (pymavlink's
    ``set_mode_auto``), continuing from the current item either way."""
    if method == "mode":
        params: tuple[float, ...] = (
            MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION,
        )  # fmt: skip
        send_command(link, CMD_DO_SET_MODE, params, policy=policy, timeout_s=timeout_s)
    elif method == "command":
        send_command(link, CMD_MISSION_START, (), policy=policy, timeout_s=timeout_s)
    else:
        raise ValueError(f"start method must be 'mode' or 'command', got {method!r}")


def set_current_item(
    link: MavlinkTransport,
    seq: int,
    *,
    policy: RetryPolicy = DEFAULT_POLICY,
    timeout_s: float | None = None,
) -> None:
    """Make item ``seq`` the next one flown: MAV_CMD_DO_SET_MISSION_CURRENT, which is
    acknowledged (MISSION_SET_CURRENT is not; common.xml prefers the command)."""
    if seq < 0:
        raise ValueError(f"mission item seq must be >= 0, got {seq}")
    send_command(
        link, CMD_DO_SET_MISSION_CURRENT, (float(seq),), policy=policy, timeout_s=timeout_s
    )


def arm(
    link: MavlinkTransport,
    *,
    wait_s: float = 30.0,
    policy: RetryPolicy = DEFAULT_POLICY,
) -> None:
    """COMPONENT_ARM_DISARM(1), asked again while the vehicle answers TEMPORARILY_REJECTED
    (PX4 does until its preflight checks pass), for at most ``wait_s``."""
    end = link.now() + wait_s
    while True:
        try:
            send_command(
                link, CMD_COMPONENT_ARM_DISARM, (1.0, 0.0), policy=policy,
                timeout_s=max(end - link.now(), 0.001),
            )  # fmt: skip
            return
        except CommandRejected as exc:
            if exc.result != MAV_RESULT_TEMPORARILY_REJECTED or link.now() + 1.0 >= end:
                raise
        # The vehicle says why in a STATUSTEXT; it will not change within a second.
        pause_end = link.now() + 1.0
        while link.now() + _EPS_S < pause_end:
            link.receive(pause_end - link.now())
