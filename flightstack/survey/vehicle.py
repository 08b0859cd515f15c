"""The SITL vehicle as a child process: its ports checked first, started, stopped for sure.

The vehicle runs in its own session, so a Ctrl-C in the terminal reaches only the survey
command, which lands the vehicle before it stops the process (SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from flightstack.survey.scenario import Scenario, ScenarioError

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def instance_ports(instance: int) -> list[tuple[str, int, str]]:
    """(host, UDP port, who binds it) for PX4 SITL instance ``instance``."""
    return [
        ("0.0.0.0", 14540 + instance, "the companion's vehicle link"),
        ("127.0.0.1", 14580 + instance, "the vehicle's API link"),
        ("127.0.0.1", 18570 + instance, "the vehicle's GCS link"),
    ]


def port_free(host: str, port: int) -> bool:
    """True if UDP ``port`` can be bound now (no SO_REUSEADDR, so any holder shows)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
    except OSError:
        return False
    finally:
        s.close()
    return True


def busy_ports(instance: int) -> list[tuple[int, str]]:
    return [
        (port, who) for host, port, who in instance_ports(instance) if not port_free(host, port)
    ]


def check_ports(instance: int) -> None:
    """``ScenarioError`` naming every port of ``instance`` already bound."""
    busy = busy_ports(instance)
    if busy:
        names = ", ".join(f"UDP {port} ({who})" for port, who in busy)
        raise ScenarioError(
            f"instance {instance}: port(s) in use: {names}; another vehicle or companion "
            f"is running there: stop it, or pick another --instance"
        )


def sitl_command(scenario: Scenario, area_file: Path, frames: Path, logs: Path) -> list[str]:
    s = scenario
    return [
        sys.executable,
        "-m",
        "sitl",
        "--instance",
        str(s.instance),
        "--speedup",
        f"{s.speedup:g}",
        "--airframe",
        s.airframe,
        "--wind-mps",
        f"{s.wind_mps:g}",
        "--wind-dir-deg",
        f"{s.wind_dir_deg:g}",
        "--turbulence",
        s.turbulence,
        "--seed",
        str(s.seed),
        "--world",
        str(s.world_seed),
        "--world-area",
        str(area_file),
        "--camera",
        s.camera.name,
        "--frames",
        str(frames),
        "--log",
        str(logs),
        "--home",
        f"{s.home.lat_deg!r},{s.home.lon_deg!r},{s.home.alt_m!r}",
    ]


def _end_with_parent() -> Callable[[], None] | None:
    """For the child before exec: SIGTERM when the survey process dies, however it dies
    (Linux ``prctl(PR_SET_PDEATHSIG)``), so that no vehicle outlives a killed survey. The
    C function is looked up here, in the parent: the forked child only calls it."""
    if not sys.platform.startswith("linux"):
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    return lambda: prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class VehicleProcess:
    """A started ``sitl`` process and the file its output goes to."""

    process: subprocess.Popen[bytes]
    log_path: Path

    @classmethod
    def start(cls, command: list[str], log_path: Path) -> VehicleProcess:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "wb") as log:
            process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=_end_with_parent(),
            )
        return cls(process, log_path)

    @property
    def pid(self) -> int:
        return self.process.pid

    def exited(self) -> int | None:
        return self.process.poll()

    def last_error(self) -> str:
        """The last line of the vehicle's output that looks like an error (or the last)."""
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln]
        except OSError:
            return ""
        errors = [ln for ln in lines if "error" in ln.lower()]
        return (errors or lines or [""])[-1].strip()

    def stop(self, timeout_s: float = 15.0) -> int:
        """SIGTERM (the vehicle closes its links and camera), SIGKILL if it lingers."""
        p = self.process
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGTERM)
                p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)  # its own session: only its group
                except ProcessLookupError:
                    pass
                p.wait(5.0)
            except ProcessLookupError:
                pass
        return int(p.returncode) if p.returncode is not None else -1
