"""The live progress line on stderr: one refreshing line on a terminal, a line every few
seconds otherwise (logs, pipes, CI)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import IO


@dataclass
class ProgressState:
    phase: str = "starting"
    survey_pct: float = 0.0
    photos: int = 0
    detected_frames: int = 0
    detections: int = 0
    patches: int = 0
    inspections: int = 0
    wind: str = ""
    battery_pct: int = -1
    vehicle_s: float = 0.0
    note: str = ""


@dataclass
class Progress:
    """Throttled rendering of a ``ProgressState`` to ``stream``."""

    stream: IO[str] | None
    period_s: float = 0.25
    log_period_s: float = 5.0
    state: ProgressState = field(default_factory=ProgressState)
    _last: float = -1e9
    _width: int = 0

    @property
    def tty(self) -> bool:
        return bool(self.stream is not None and getattr(self.stream, "isatty", lambda: False)())

    def line(self) -> str:
        s = self.state
        battery = f"{s.battery_pct} %" if s.battery_pct >= 0 else "n/a"
        text = (
            f"[{s.phase}] survey {s.survey_pct:5.1f} % | photos {s.photos} "
            f"(detected {s.detected_frames}) | detections {s.detections} | patches {s.patches}"
            f" | inspections {s.inspections} | wind {s.wind or 'n/a'} | battery {battery}"
            f" | t {s.vehicle_s:6.1f} s"
        )
        return text + (f" | {s.note}" if s.note else "")

    def update(self, force: bool = False, **values: object) -> None:
        for key, value in values.items():
            setattr(self.state, key, value)
        if self.stream is None:
            return
        now = time.monotonic()
        period = self.period_s if self.tty else self.log_period_s
        if not force and now - self._last < period:
            return
        self._last = now
        text = self.line()
        if self.tty:
            pad = max(0, self._width - len(text))
            self.stream.write("\r" + text + " " * pad)
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own (events), without breaking the refreshing line."""
        if self.stream is None:
            return
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self._width = 0
        self.stream.write(text + "\n")
        self.stream.flush()
        self._last = -1e9

    def finish(self) -> None:
        self.update(force=True)
        if self.tty and self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0
