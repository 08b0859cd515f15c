"""The online detector in its own process, so the control loop never waits for the CNN.

The companion's loop must send a setpoint every 10 ms of vehicle time; one frame's tiling,
CNN and geolocation take a few hundred milliseconds. ``DetectorProcess`` runs
``mission.detection.OnlineDetector`` in a spawned process (one torch thread, SIGINT
ignored: the parent decides when it stops) with ``DetectionLog`` as its sink, so every
finished frame is on disk (fsynced) before its result comes back. Records go in as plain
dicts (CAMERA_IMAGE_CAPTURED fields decoded), results come back as ``FrameResult``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightstack.camera import Camera
from flightstack.geodetic import Home

MERGE_PERIOD_S = 2.0


@dataclass
class DetectorConfig:
    out_dir: Path  # DetectionLog's folder (detections.jsonl)
    camera: Camera
    home: Home  # until ``DetectorProcess.set_home``
    weights: Path | None = None
    threads: int = 1
    confidence: float = 0.9  # a tile this confident counts a frame in ``PatchSummary``
    nice: int = 10  # the flight's processes come first on a busy computer


@dataclass(frozen=True)
class PatchSummary:
    """What the flight needs of a merged patch (the merge runs in the detector process)."""

    polygon_ne_m: Any  # shapely Polygon: the patch's convex hull, simplified to 0.2 m
    centroid_ne_m: tuple[float, float]
    area_m2: float
    confidence: float
    strong_frames: tuple[int, ...]  # frames with a tile of at least the config's confidence
    tiles: int


def capture_record(m: Any) -> dict[str, Any]:
    """A CAMERA_IMAGE_CAPTURED message as the record ``OnlineDetector.add_frame`` reads."""
    url = m.file_url
    if isinstance(url, bytes):
        url = url.decode("utf-8", "replace")
    url = str(url).rstrip("\x00")
    return {
        "image_index": int(m.image_index),
        "time_usec": int(m.time_boot_ms) * 1000,
        "time_utc_usec": int(m.time_utc) or None,
        "lat_deg": m.lat * 1e-7,
        "lon_deg": m.lon * 1e-7,
        "relative_alt_m": m.relative_alt * 1e-3,
        "alt_msl_m": m.alt * 1e-3,
        "q": [float(v) for v in m.q],
        "file_url": url,
        "capture_result": int(m.capture_result),
    }


def _backlog(inbox: Any) -> int:
    try:
        return int(inbox.qsize())
    except NotImplementedError:  # pragma: no cover - macOS
        return 0


def _worker(config: DetectorConfig, inbox: Any, outbox: Any) -> None:  # pragma: no cover
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops us, after Ctrl-C too
    try:
        os.nice(config.nice)
    except OSError:
        pass
    try:
        import cv2
        import torch

        torch.set_num_threads(config.threads)
        cv2.setNumThreads(1)
        from mission.classifier import Classifier
        from mission.detection import FrameDetector, OnlineDetector, merge_detections
        from mission.detections_io import DetectionLog

        classifier = Classifier.load(config.weights)
        probe = FrameDetector(classifier, config.camera, config.home)
        log = DetectionLog(config.out_dir)
    except Exception as exc:  # any failure to start is reported, never a silent hang
        outbox.put(("error", f"{type(exc).__name__}: {exc}"))
        return
    online = OnlineDetector(probe, None, log)
    fresh, merged_at, merging, merge_period = False, -1e9, True, MERGE_PERIOD_S
    outbox.put(
        (
            "ready",
            {
                "weights": classifier.source,
                "architecture": classifier.metadata.architecture,
                "threshold": probe.threshold,
            },
        )
    )
    try:
        while True:
            item = inbox.get()
            if item is None:
                break
            if isinstance(item, Home):  # the vehicle's home, once it is known
                online.detector = FrameDetector(classifier, config.camera, item)
                continue
            if item == "landed":  # nothing left to confirm: no more merges
                merging = False
                continue
            before = len(online.results)
            online.add_frame(item)
            if len(online.results) > before:
                result = online.results[-1]
                summaries = None
                fresh = fresh or bool(result.detections)
                # The merge grows with the detections: at most every MERGE_PERIOD_S.
                if (
                    merging
                    and fresh
                    and time.monotonic() - merged_at >= merge_period
                    and _backlog(inbox) <= 2  # catch up with the frames first
                ):
                    fresh, merged_at = False, time.monotonic()
                    summaries = [
                        PatchSummary(
                            p.polygon_ne_m.convex_hull.simplify(0.2),
                            p.centroid_ne_m,
                            p.area_m2,
                            p.confidence,
                            tuple(
                                sorted(
                                    {
                                        d.image_index
                                        for d in p.detections
                                        if d.confidence >= config.confidence
                                    }
                                )
                            ),
                            len(p.detections),
                        )
                        for p in merge_detections(online.detections)
                    ]
                    # The merge grows with the detections: never more than a third of
                    # the worker's time.
                    merge_period = max(MERGE_PERIOD_S, 3.0 * (time.monotonic() - merged_at))
                outbox.put(("frame", (result, summaries)))
            else:
                index, file, error = online.failures[-1]
                outbox.put(("failed", (index, file, error)))
    finally:
        log.close()
        outbox.put(("done", {"tiles": online.tiles, "classify_s": online.classify_seconds}))


@dataclass
class DetectorProcess:
    """The parent's side: ``submit`` records, ``poll`` results, ``close`` (see module doc)."""

    config: DetectorConfig
    submitted: int = 0
    answered: int = 0
    error: str | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._inbox = ctx.Queue()
        self._outbox = ctx.Queue()
        self._process = ctx.Process(
            target=_worker,
            args=(self.config, self._inbox, self._outbox),
            name="survey-detector",
            daemon=True,
        )
        self._process.start()
        self._closed = False
        # A message larger than the pipe is read only as fast as the (low-priority) worker
        # writes it: a thread takes that wait, the control loop only ever takes a deque.
        self._received: deque[tuple[str, Any]] = deque()
        self._reader = threading.Thread(target=self._read, name="detector-reader", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                message = self._outbox.get(timeout=0.5)
            except queue.Empty:
                if self._closed and not self._process.is_alive():
                    return
                continue
            except (EOFError, OSError, ValueError):
                return
            self._received.append(message)
            if message[0] == "done":
                return

    @property
    def pid(self) -> int | None:
        return self._process.pid

    @property
    def pending(self) -> int:
        return self.submitted - self.answered

    def alive(self) -> bool:
        return self._process.is_alive()

    def set_home(self, home: Home) -> None:
        """Geolocate from ``home`` (the vehicle's, known once connected)."""
        self._inbox.put(home)

    def landed(self) -> None:
        """The flight is over: no patch summaries needed any more (frames still come)."""
        self._inbox.put("landed")

    def submit(self, record: dict[str, Any]) -> None:
        self._inbox.put(record)
        self.submitted += 1

    def poll(self) -> list[tuple[str, Any]]:
        """Every message waiting: ("frame", (FrameResult, [PatchSummary] or None when the
        frame added no detection)), ("failed", (index, file, error))."""
        out = []
        while self._received:
            kind, payload = self._received.popleft()
            if kind == "ready":
                self.info = payload
            elif kind == "error":
                self.error = payload
            elif kind in ("frame", "failed"):
                self.answered += 1
                out.append((kind, payload))
        return out

    def wait_ready(self, timeout_s: float, cancel: Any = lambda: False) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.info and self.error is None and time.monotonic() < deadline:
            if cancel():
                return
            if not self.alive():
                self.poll()
                if not self.info and self.error is None:
                    self.error = "the detector process exited while starting"
                break
            time.sleep(0.05)
            self.poll()

    def drain(self, timeout_s: float, on_message: Any) -> bool:
        """Wait up to ``timeout_s`` for every submitted frame; True if all answered."""
        deadline = time.monotonic() + timeout_s
        while self.pending > 0 and time.monotonic() < deadline and self.alive():
            for message in self.poll():
                on_message(message)
            time.sleep(0.02)
        for message in self.poll():
            on_message(message)
        return self.pending == 0

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the process: the end marker, then terminate and kill if it does not go."""
        if self._closed:
            return
        self._closed = True
        try:
            self._inbox.put(None)
        except (OSError, ValueError):
            pass
        self._process.join(timeout_s)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(2.0)
        self._reader.join(2.0)
        for q in (self._inbox, self._outbox):
            q.close()
            q.cancel_join_thread()
