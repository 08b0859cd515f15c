"""The vehicle's camera payload: render and write frames off the simulation loop.

``capture`` only copies the poses and queues the job (bounded queue); one worker thread
renders from the true pose, writes the JPEG and record, and hands finished records back
through ``completed`` for CAMERA_IMAGE_CAPTURED (MAVLink common.xml, message 263). A frame
that fails is reported in ``failed`` (and logged) with the reason; it never stops the worker
or the vehicle. A full queue makes ``capture`` wait for room (``wait_when_busy``, for
simulations not paced to the wall clock) or drop the frame as failed (paced ones, whose
telemetry must not stall: a real camera drops frames when busy too).
"""

from __future__ import annotations

import datetime as dt
import logging
import queue
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.camera import R_NADIR_CAM_TO_FRD, Camera
from flightstack.geodetic import Home, ned_to_geodetic
from flightstack.state import VehicleState
from sitl.world.capture import (
    CaptureRecord,
    camera_dict,
    frame_file_name,
    utc_usec,
    write_capture,
)
from sitl.world.errors import CaptureError
from sitl.world.render import render_frame
from sitl.world.world import World

_LOG = logging.getLogger(__name__)
#: Domain tag of the seed sequences of flight frames (tiles use another).
FRAME_DOMAIN = 0xF4A3E
#: Default UTC time of simulation time zero (EXIF needs a date).
DEFAULT_EPOCH_UTC = dt.datetime(2026, 1, 1, 6, 0, 0, tzinfo=dt.UTC)


@dataclass(frozen=True)
class CaptureFailure:
    """A frame that was triggered but not written (``capture_result`` 0 in MAVLink)."""

    image_index: int
    time_usec: int
    reason: str


@dataclass(frozen=True)
class _Job:
    image_index: int
    time_s: float
    estimate: VehicleState
    truth: VehicleState


class CameraPayload:
    """A downward camera that renders ``world`` and writes frames into ``frames_dir``."""

    def __init__(
        self,
        world: World,
        camera: Camera,
        frames_dir: str | Path,
        home: Home,
        *,
        queue_size: int = 32,
        wait_when_busy: bool = True,
        epoch_utc: dt.datetime = DEFAULT_EPOCH_UTC,
        r_cam_to_frd: np.ndarray = R_NADIR_CAM_TO_FRD,
    ) -> None:
        self.world = world
        self.camera = camera
        self.frames_dir = Path(frames_dir)
        self.home = home
        self.epoch_utc = epoch_utc
        self.r_cam_to_frd = np.asarray(r_cam_to_frd, dtype=float)
        try:
            self.frames_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CaptureError(
                f"{self.frames_dir}: cannot create the frames directory ({exc})"
            ) from exc
        self._queue: queue.Queue[_Job | None] = queue.Queue(maxsize=queue_size)
        self.wait_when_busy = wait_when_busy
        self._lock = threading.Lock()
        self._done: list[CaptureRecord] = []
        self._failed: list[CaptureFailure] = []
        self._next_index = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="camera-payload", daemon=True)
        self._thread.start()

    def warm_up(self) -> None:
        """Render one frame over the world's middle and discard it, so that the renderer's
        compiled kernels are loaded (or, on a fresh install, compiled) before the vehicle
        serves its clients: compiling holds the GIL for seconds, and in the camera thread at
        the first photo it would stall the vehicle's telemetry."""
        n, e = np.asarray(self.world.area_ne_m, dtype=float).mean(axis=0)
        render_frame(
            self.world, self.camera, np.array([n, e, -30.0]), np.array([1.0, 0.0, 0.0, 0.0]),
            np.random.default_rng(0), r_cam_to_frd=self.r_cam_to_frd,
        )  # fmt: skip

    def capture(self, time_s: float, estimate: VehicleState, truth: VehicleState) -> int:
        """Trigger one frame at simulation time ``time_s``; returns its image index."""
        if self._closed:
            raise CaptureError("capture on a closed camera payload")
        index = self._next_index
        self._next_index += 1
        job = _Job(index, float(time_s), estimate.copy(), truth.copy())
        if self.wait_when_busy:  # an unpaced simulation waits rather than lose frames
            self._queue.put(job)
        else:  # a paced one must not stall its telemetry: a busy camera drops the frame
            try:
                self._queue.put_nowait(job)
            except queue.Full:
                self._fail(job, "camera busy: capture queue full, frame dropped")
        return index

    def completed(self) -> list[CaptureRecord]:
        """Records of the frames finished since the last call, in image order."""
        with self._lock:
            out, self._done = self._done, []
        return out

    def failed(self) -> list[CaptureFailure]:
        """Frames that failed since the last call."""
        with self._lock:
            out, self._failed = self._failed, []
        return out

    def close(self) -> None:
        """Finish the queued frames and stop the worker."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join()

    def __enter__(self) -> CameraPayload:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _fail(self, job: _Job, reason: str) -> None:
        _LOG.error("camera: image %d at t=%.3f s failed: %s", job.image_index, job.time_s, reason)
        with self._lock:
            self._failed.append(
                CaptureFailure(job.image_index, int(round(job.time_s * 1e6)), reason)
            )

    def _run(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            try:
                record = self._take(job)
            except Exception as exc:
                self._fail(job, f"{type(exc).__name__}: {exc}")
                continue
            with self._lock:
                self._done.append(record)

    def _take(self, job: _Job) -> CaptureRecord:
        est, truth = job.estimate, job.truth
        rng = np.random.default_rng([FRAME_DOMAIN, self.world.seed & 0xFFFFFFFF, job.image_index])
        image = render_frame(
            self.world, self.camera, truth.pos_ned_m, truth.q_frd_to_ned, rng,
            r_cam_to_frd=self.r_cam_to_frd,
        )  # fmt: skip
        lat, lon, alt = ned_to_geodetic(np.asarray(est.pos_ned_m, dtype=float), self.home)
        record = CaptureRecord(
            image_index=job.image_index,
            time_usec=int(round(job.time_s * 1e6)),
            file_name=frame_file_name(job.image_index),
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=alt,
            relative_alt_m=-float(est.pos_ned_m[2]),
            position_ned_m=_t3(est.pos_ned_m),
            q_frd_to_ned=_t4(est.q_frd_to_ned),
            truth_position_ned_m=_t3(truth.pos_ned_m),
            truth_q_frd_to_ned=_t4(truth.q_frd_to_ned),
            camera=camera_dict(self.camera),
            time_utc_usec=utc_usec(self.epoch_utc, job.time_s),
            home={
                "lat_deg": self.home.lat_deg,
                "lon_deg": self.home.lon_deg,
                "alt_m": self.home.alt_m,
            },
        )
        write_capture(self.frames_dir, record, image)
        return record


def _t3(v: np.ndarray) -> tuple[float, float, float]:
    a = [float(x) for x in np.asarray(v).reshape(3)]
    return a[0], a[1], a[2]


def _t4(v: np.ndarray) -> tuple[float, float, float, float]:
    a = [float(x) for x in np.asarray(v).reshape(4)]
    return a[0], a[1], a[2], a[3]
