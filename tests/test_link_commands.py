"""``mission upload|download|clear|start|status`` against a real ``sitl`` process over UDP.

The subcommands run in this process (their parser and handlers, as ``mission`` registers
them) against SITL instances 31-33, one of them behind a lossy UDP proxy; Ctrl-C is tested
on a child process. Progress arithmetic is tested on its own at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest
from sitl_process import sitl_vehicle

from mission import link_commands
from mission.link_commands import MissionProgress, ProgressView, format_progress
from mission.plan import load_plan, plan_from_items, write_plan
from mission.transfer import same_mission
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem

HOME = (9.6, 41.85, 1200.0)  # the SITL's default home
LAT0, LON0 = round(HOME[0] * 1e7), round(HOME[1] * 1e7)


@contextmanager
def vehicle(instance: int, speedup: float = 2.0):
    with (
        tempfile.TemporaryFile("w+") as log,
        sitl_vehicle(instance, speedup, stdout=subprocess.DEVNULL, stderr=log) as process,
    ):
        try:
            yield process
        except AssertionError as exc:  # say what the vehicle said
            log.seek(0)
            raise AssertionError(
                f"{exc}\n--- sitl {instance} stderr ---\n{log.read()[-3000:]}"
            ) from None


def url(instance: int) -> str:
    return f"udpin://0.0.0.0:{14540 + instance}"


def cli(capsys, *argv: str) -> tuple[int, str, str]:
    """Run one link subcommand as ``mission`` would; (exit code, stdout, stderr)."""
    parser = argparse.ArgumentParser(prog="mission")
    link_commands.register(parser.add_subparsers(dest="command"))
    capsys.readouterr()
    code = parser.parse_args(list(argv)).func(parser.parse_args(list(argv)))
    out, err = capsys.readouterr()
    return code, out, err


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def survey(n: int, north_m: float = 0.0) -> list[MissionItem]:
    """Takeoff, n-2 waypoints 3 m apart, RTL; waypoints start ``north_m`` north of home."""
    step = round(3.0 / 111_320 * 1e7)
    items = [MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1,
                         0.0, 0.0, 0.0, math.nan, LAT0, LON0, 5.0)]  # fmt: skip
    for seq in range(1, n - 1):
        lat = LAT0 + round(north_m / 111_320 * 1e7) + step * seq
        items.append(MissionItem(seq, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_WAYPOINT, 0, 1,
                                 0.0, 1.0, 0.0, math.nan, lat, LON0, 5.0))  # fmt: skip
    items.append(MissionItem(n - 1, mi.FRAME_MISSION, mi.NAV_RETURN_TO_LAUNCH, 0, 1,
                             0.0, 0.0, 0.0, 0.0, 0, 0, 0.0))  # fmt: skip
    return items


def plan_file(tmp_path, name: str, items: list[MissionItem]) -> str:
    path = tmp_path / name
    write_plan(plan_from_items(items, HOME), path)
    return str(path)


# -- transfers over loopback ------------------------------------------------------------------


def test_upload_download_clear_and_a_failed_upload_keeps_the_mission(tmp_path, capsys):
    items = survey(30)
    good = plan_file(tmp_path, "good.plan", items)
    bad_items = [*survey(12, north_m=50.0)]
    bad_items[5] = MissionItem(5, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, 999, 0, 1,
                               0.0, 0.0, 0.0, 0.0, LAT0, LON0, 5.0)  # fmt: skip
    bad = plan_file(tmp_path, "bad.plan", bad_items)
    with vehicle(31):
        code, out, err = cli(capsys, "upload", good, "--connect", url(31), "--timeout", "20",
                             "--json")  # fmt: skip
        assert code == 0, err
        summary = last_json(out)
        assert summary["items"] == 30 and summary["uploaded"] and 0 < summary["upload_s"] < 2
        assert "uploaded 30 items" in out

        code, out, err = cli(capsys, "upload", bad, "--connect", url(31), "--json")
        assert code == 1
        assert "MAV_MISSION_UNSUPPORTED" in err and "keeps its previous mission" in err
        assert last_json(out)["previous_mission_kept"] is True

        back = tmp_path / "back.plan"
        code, out, err = cli(capsys, "download", "--connect", url(31), "-o", str(back), "--json")
        assert code == 0, err
        assert last_json(out)["items"] == 30
        downloaded = load_plan(back)
        assert same_mission(downloaded.items, items)
        assert downloaded.planned_home[:2] == pytest.approx(HOME[:2], abs=1e-6)

        code, out, err = cli(capsys, "clear", "--connect", url(31), "--json")
        assert code == 0 and last_json(out)["cleared"] is True, err
        code, out, _ = cli(capsys, "download", "--connect", url(31), "-o", str(back), "--json")
        assert code == 0 and last_json(out)["items"] == 0 and load_plan(back).items == ()


def test_bad_url_silence_and_unreadable_plan_are_one_line_errors(tmp_path, capsys):
    plan = plan_file(tmp_path, "p.plan", survey(5))
    code, out, err = cli(capsys, "upload", plan, "--connect", "http://x:1", "--json")
    assert code == 1 and "unknown scheme 'http'" in err and len(err.splitlines()) == 1
    assert "error" in last_json(out)
    started = time.monotonic()
    code, _, err = cli(capsys, "status", "--connect", url(39), "--timeout", "1")
    assert code == 1 and "no heartbeat" in err and time.monotonic() - started < 4
    broken = tmp_path / "broken.plan"
    broken.write_text("{not json")
    code, _, err = cli(capsys, "upload", str(broken), "--connect", url(39))
    assert code == 1 and "broken.plan" in err and "not valid JSON" in err
    with pytest.raises(SystemExit) as usage:
        cli(capsys, "clear", "--timeout", "-3")
    assert usage.value.code == 2


# -- 20 % loss both ways, through a UDP proxy -------------------------------------------------


class LossyProxy:
    """Forwards UDP between a client and a vehicle, dropping each datagram with ``loss``."""

    def __init__(self, vehicle_sends_to: int, vehicle_listens_on: int, loss: float, seed: int):
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", vehicle_sends_to))
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side.bind(("127.0.0.1", 0))
        self.port = self.client_side.getsockname()[1]
        self.vehicle = ("127.0.0.1", vehicle_listens_on)
        self.client: tuple[str, int] | None = None
        self.loss = loss
        self.rng = np.random.default_rng(seed)
        self.forwarded = self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _pass(self) -> bool:
        if self.rng.random() < self.loss:
            self.dropped += 1
            return False
        self.forwarded += 1
        return True

    def _run(self) -> None:
        sockets = [self.vehicle_side, self.client_side]
        while not self._stop.is_set():
            ready, _, _ = select.select(sockets, [], [], 0.05)
            for sock in ready:
                data, address = sock.recvfrom(65535)
                if sock is self.client_side:
                    self.client = address
                    if self._pass():
                        self.vehicle_side.sendto(data, self.vehicle)
                elif self.client is not None and self._pass():
                    self.client_side.sendto(data, self.client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.vehicle_side.close()
        self.client_side.close()


def test_upload_and_download_through_20_percent_loss_both_ways(tmp_path, capsys):
    items = survey(40)
    plan = plan_file(tmp_path, "lossy.plan", items)
    back = tmp_path / "back.plan"
    proxy = LossyProxy(14540 + 32, 14580 + 32, loss=0.2, seed=32)
    try:
        with vehicle(32):
            via = f"udpout://127.0.0.1:{proxy.port}"
            code, out, err = cli(capsys, "upload", plan, "--connect", via, "--timeout", "20",
                                 "--json")  # fmt: skip
            assert code == 0, err
            assert last_json(out)["items"] == 40
            code, out, err = cli(capsys, "download", "--connect", via, "--timeout", "20",
                                 "-o", str(back), "--json")  # fmt: skip
            assert code == 0, err
    finally:
        proxy.close()
    assert same_mission(load_plan(back).items, items)
    assert 0.15 < proxy.dropped / (proxy.dropped + proxy.forwarded) < 0.25


# -- start and status on a flying vehicle -----------------------------------------------------


def test_start_then_status_follows_the_mission_until_it_finishes(tmp_path, capsys):
    plan = plan_file(tmp_path, "short.plan", survey(4, north_m=6.0))
    with vehicle(33, speedup=3.0):
        code, _, err = cli(capsys, "upload", plan, "--connect", url(33), "--timeout", "20")
        assert code == 0, err
        code, out, err = cli(capsys, "status", "--connect", url(33), "--once", "--json")
        assert code == 0, err
        once = last_json(out)
        assert len(out.strip().splitlines()) == 2 and "item 1/4" in out
        assert (once["current"], once["total"], once["armed"], once["finished"]) == (
            0, 4, False, False,
        )  # fmt: skip
        # A fresh vehicle may stall for seconds on its first arming (lazy compilation on
        # a loaded machine): the generous timeouts are for that, not for the protocol.
        code, out, err = cli(capsys, "start", "--connect", url(33), "--arm", "--timeout", "40",
                             "--json")  # fmt: skip
        assert code == 0, err
        assert last_json(out)["started"] and last_json(out)["armed"]
        started = time.monotonic()
        code, out, err = cli(capsys, "status", "--connect", url(33), "--timeout", "40", "--json")
        assert code == 0, err
        assert time.monotonic() - started < 120
        lines = out.strip().splitlines()
        final = json.loads(lines[-1])
        assert final["finished"] and final["total"] == 4 and final["reached"] == 3
        assert any("MISSION" in line and line.startswith("[") for line in lines[:-1])
        assert "finished" in lines[-2]


def test_ctrl_c_ends_status_cleanly():
    script = (
        "import argparse, sys\n"
        "from mission import link_commands\n"
        "p = argparse.ArgumentParser(prog='mission')\n"
        "link_commands.register(p.add_subparsers())\n"
        "a = p.parse_args(sys.argv[1:])\n"
        "sys.exit(a.func(a))\n"
    )
    with vehicle(34):
        child = subprocess.Popen(
            [sys.executable, "-c", script, "status", "--connect", url(34), "--timeout", "20"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        try:
            assert child.stdout is not None
            first = child.stdout.readline()  # a progress line: it is connected and running
            assert first.startswith("[")
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=10)
        finally:
            if child.poll() is None:
                child.kill()
    assert child.returncode == 130
    assert "interrupted" in err and "Traceback" not in err


# -- progress arithmetic ----------------------------------------------------------------------


class Msg:
    def __init__(self, kind: str, src=(1, 1), **fields):
        self._kind, self._src = kind, src
        self.__dict__.update(fields)

    def get_type(self):
        return self._kind

    def get_srcSystem(self):
        return self._src[0]

    def get_srcComponent(self):
        return self._src[1]


def test_progress_distance_eta_and_the_end_of_the_mission():
    items = survey(5)  # waypoints 3 m apart going north from home + 3 m
    progress = MissionProgress(items, (1, 1))
    assert progress.view() == ProgressView(None, 5, None, None, None, None, None, False)
    progress.update(Msg("MISSION_CURRENT", seq=2, total=5, mission_state=3))
    progress.update(Msg("GLOBAL_POSITION_INT", lat=LAT0, lon=LON0, relative_alt=5000,
                        alt=1_205_000, vx=200, vy=0))  # fmt: skip
    progress.update(Msg("HEARTBEAT", base_mode=129 | 28, custom_mode=0x04040000))
    view = progress.view()
    assert view.distance_m == pytest.approx(6.0, abs=0.05)  # item 2 is 2 × 3 m north
    assert view.eta_s == pytest.approx(9.0 / 2.0, abs=0.05)  # 6 m + 3 m at 2 m/s
    assert (view.mode, view.armed, view.finished) == ("MISSION", True, False)
    assert format_progress(view).startswith("[" + "#" * 10 + "." * 14 + "] item 3/5  next 6 m")
    assert not progress.update(Msg("MISSION_CURRENT", src=(7, 1), seq=0, total=5))
    progress.update(Msg("MISSION_ITEM_REACHED", seq=4))
    assert progress.view().finished and progress.view().eta_s == 0.0
    assert "finished" in format_progress(progress.view())


def test_progress_ends_when_the_vehicle_lands_after_the_mission():
    progress = MissionProgress([], (1, 1))
    progress.update(Msg("HEARTBEAT", base_mode=129 | 28, custom_mode=0x04040000))
    assert not progress.finished
    progress.update(Msg("HEARTBEAT", base_mode=1 | 28, custom_mode=0x03040000))
    assert progress.finished
    assert MissionProgress([], (1, 1)).finished is False
