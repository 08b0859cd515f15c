"""The simulated vehicle: plant, wind and sensors in the world, the autopilot on board.

``Simulator.cycle()`` advances one control period (250 Hz): the sensors sample the true
state, the autopilot's estimator takes the samples, the autopilot runs its control cycle,
and the plant integrates the rotor commands in the wind for ``control_period_steps``
physics steps (1 kHz). Pure simulation: no sockets and no wall clock (the MAVLink server
and the pacer wrap it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from flightstack.airframe import load_airframe
from flightstack.geodetic import DEFAULT_HOME, Home
from flightstack.measurements import ImuSample, SensorReadings
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.mavlink.telemetry import CapturedImage, VehicleSnapshot, cached_property
from sitl.plant import Plant
from sitl.sensors import GpsNoise, SensorSuite
from sitl.vehicle.autopilot import Autopilot
from sitl.vehicle.commander import SysStatusBits
from sitl.vehicle.sensing import read_and_predict
from sitl.wind import Wind
from sitl.wind.dryden import DrydenTurbulence

HEALTH_PERIOD_S = 0.1  # health bits are re-derived at 10 Hz (SYS_STATUS streams at 5 Hz)

# MIL-F-8785C turbulence intensity by name: W20 (m/s) = 15 / 30 / 45 kt.
TURBULENCE_W20_MPS = {"none": 0.0, "light": 7.7, "moderate": 15.4, "severe": 23.2}


@dataclass(frozen=True)
class SimulatorConfig:
    airframe: str = "iris"
    home: Home = DEFAULT_HOME
    wind_speed_mps: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"
    gnss: str = "rtk"
    seed: int = 1
    attitude_law: str = "asmc"
    dt_s: float = 0.001
    control_period_steps: int = 4

    def __post_init__(self) -> None:
        if self.turbulence not in TURBULENCE_W20_MPS:
            choices = ", ".join(TURBULENCE_W20_MPS)
            raise ValueError(f"turbulence must be one of {choices}, got {self.turbulence!r}")
        if self.gnss not in ("rtk", "standard"):
            raise ValueError(f"gnss must be 'rtk' or 'standard', got {self.gnss!r}")


class CaptureRecordLike(Protocol):
    """A frame written (``sitl.world.CaptureRecord`` is one); read-only fields."""

    @property
    def image_index(self) -> int: ...
    @property
    def time_usec(self) -> int: ...
    @property
    def time_utc_usec(self) -> int: ...
    @property
    def file_name(self) -> str: ...
    @property
    def lat_deg(self) -> float: ...
    @property
    def lon_deg(self) -> float: ...
    @property
    def alt_msl_m(self) -> float: ...
    @property
    def relative_alt_m(self) -> float: ...
    @property
    def q_frd_to_ned(self) -> tuple[float, float, float, float]: ...


class CaptureFailureLike(Protocol):
    @property
    def image_index(self) -> int: ...
    @property
    def time_usec(self) -> int: ...


class CameraPayload(Protocol):
    """What the simulator needs of a camera (``sitl.world.CameraPayload`` is one)."""

    frames_dir: Path

    def capture(self, time_s: float, estimate: VehicleState, truth: VehicleState) -> int: ...
    def completed(self) -> Sequence[CaptureRecordLike]: ...
    def failed(self) -> Sequence[CaptureFailureLike]: ...


class Simulator:
    def __init__(self, config: SimulatorConfig, camera: CameraPayload | None = None) -> None:
        self.config = config
        self.camera = camera
        airframe = load_airframe(config.airframe)
        self.airframe = airframe
        wind_rng, sensor_rng = np.random.default_rng(config.seed).spawn(2)
        w20 = TURBULENCE_W20_MPS[config.turbulence]
        turbulence = DrydenTurbulence(wind_rng, w20_mps=w20) if w20 > 0 else None
        self.wind = Wind(config.wind_speed_mps, config.wind_from_deg, turbulence)
        gnss = GpsNoise.rtk() if config.gnss == "rtk" else GpsNoise.standard()
        self.sensors = SensorSuite(sensor_rng, home=config.home, gps_noise=gnss)
        self.plant = Plant(airframe, dt_s=config.dt_s)
        self._clock = self.plant.clock  # the plant keeps its clock for life
        self.autopilot = Autopilot(
            airframe, config.home, attitude_law=config.attitude_law,
            field_ned_ga=self.sensors.mag.field_ned_ga,
        )  # fmt: skip
        self._command = np.zeros(dynamics.NUM_ROTORS)
        self._sensed = False  # whether the sensors sampled yet
        self._health_bits: tuple[float, SysStatusBits] | None = None  # (time, bits)
        # The config is frozen: the control period, read every cycle, is worked out once.
        self._control_dt_s = config.dt_s * config.control_period_steps

    @property
    def time_s(self) -> float:
        clock = self._clock  # ``plant.time_s``, read several times a cycle
        return clock.steps * clock.dt_s

    @property
    def control_dt_s(self) -> float:
        return self._control_dt_s

    def cycle(self) -> None:
        """One control period: the autopilot runs its control cycle on what it sensed, the
        plant integrates the held rotor commands for ``control_period_steps`` physics steps
        in the wind of that period (one compiled call; the IMU averages those steps), and
        the sensors sample the period at its end, so the telemetry sent after the cycle
        carries samples of the vehicle's time, not of one period before."""
        plant = self.plant
        if not self._sensed:
            self._sense()
        time_s = plant.time_s
        control_dt_s = self._control_dt_s
        self._command = self.autopilot.control(time_s, control_dt_s)
        self._trigger_camera()
        truth = plant.state_view  # read before the plant steps, kept by no one
        air = self.wind.sample(time_s, control_dt_s, truth.pos_ned_m, truth.vel_ned_mps)
        # The plant sums its steps' specific force and rate into the IMU's own sums.
        steps, imu = self.config.control_period_steps, self.sensors.imu
        plant.step_many(steps, self._command, air.velocity_ned_mps, air.force_ned_n, imu.sums)
        imu.offered(steps)
        self._sense()

    def _sense(self) -> None:
        """The sensors sample now and the autopilot takes the readings. In the usual cycle
        (the IMU's reading compiled, the filter on its usual prediction) the IMU reading and
        the EKF's prediction with it run as one compiled call (``sensing``), and the autopilot
        is handed only the aiding samples due, if any; the numbers are those of the general
        path, bit for bit."""
        plant = self.plant
        truth = plant.state_view
        sensors, autopilot = self.sensors, self.autopilot
        imu = sensors.imu
        if not self._sensed:  # nothing integrated yet: the IMU feels the force right now
            imu.offer(np.concatenate((plant.specific_force_frd_mps2, truth.omega_frd_radps)), 1)
            self._sensed = True
        time_s = plant.time_s
        prediction = autopilot.ekf.usual_prediction(time_s) if imu.compiled else None
        if prediction is None:
            autopilot.sense(SensorReadings(imu.read(time_s), *sensors.sample_aiding(time_s, truth)))
            return
        # The usual cycle: the IMU reading and the filter's prediction in one compiled call.
        sample = None
        due = imu.due(time_s)
        if due is not None:
            dt_s, normals, count = due
            accel, gyro = np.empty(3), np.empty(3)
            filter_buffer, prev_gyro, prev_accel, dt_total = prediction
            predicted = read_and_predict(
                imu.buffer, count, dt_s, normals, accel, gyro, filter_buffer, prev_accel,
                prev_gyro, dt_total,
            )  # fmt: skip
            sample = ImuSample(time_s, accel, gyro)
            if predicted:
                autopilot.ekf.predicted(time_s, gyro, accel)
                autopilot.sensed_imu(sample)
                sample = None  # taken
        gps, baro, mag = sensors.sample_aiding(time_s, truth)
        if sample is not None or gps is not None or baro is not None or mag is not None:
            autopilot.sense(SensorReadings(sample, gps, baro, mag))

    def _trigger_camera(self) -> None:
        """Shoot the frames the navigator asked for, with the pose the autopilot flew on."""
        triggers = self.autopilot.camera_triggers
        if not triggers:
            return
        estimate = self.autopilot.last_estimate
        if self.camera is not None and estimate is not None:
            truth = self.plant.state  # a copy: the payload keeps it
            for trigger in triggers:
                self.camera.capture(trigger.time_s, estimate, truth)
        triggers.clear()

    def captured_images(self) -> list[CapturedImage]:
        """Frames the camera finished (or failed) since the last call, for the links."""
        if self.camera is None:
            return []
        records = self.camera.completed()
        failed = self.camera.failed()
        if not (records or failed):
            return []  # the usual cycle: no path to resolve
        frames_dir = self.camera.frames_dir.resolve()
        images = [
            CapturedImage(
                r.image_index,
                r.time_usec,
                r.time_utc_usec,
                r.lat_deg,
                r.lon_deg,
                r.alt_msl_m,
                r.relative_alt_m,
                r.q_frd_to_ned,
                (frames_dir / r.file_name).as_uri(),
            )
            for r in records
        ]
        images += [CapturedImage(f.image_index, f.time_usec, ok=False) for f in failed]
        return sorted(images, key=lambda image: image.image_index)

    def _sys_status_bits(self, time_s: float) -> SysStatusBits:
        """The SYS_STATUS bits, re-derived when a snapshot is taken 0.1 s after the last."""
        if self._health_bits is None or time_s - self._health_bits[0] >= HEALTH_PERIOD_S:
            ap = self.autopilot
            self._health_bits = (time_s, ap.commander.sys_status_bits(ap.health(time_s), time_s))
        return self._health_bits[1]

    def snapshot(self) -> VehicleSnapshot:
        ap = self.autopilot
        c = ap.commander
        time_s = self.time_s
        bits = self._sys_status_bits(time_s)
        battery = ap.battery.state
        mission = ap.mission
        truth = self.plant.state
        estimate = ap.last_estimate if ap.last_estimate is not None else ap.estimate
        return VehicleSnapshot(
            time_s=time_s,
            estimate=estimate,
            truth=truth,
            home=self.config.home,
            armed=c.armed,
            base_mode=c.base_mode,
            custom_mode=c.custom_mode,
            system_status=int(c.system_status),
            landed_state=ap.landed_state,
            sensors_present=bits.present,
            sensors_enabled=bits.enabled,
            sensors_health=bits.health,
            battery_voltage_v=battery.voltage_v,
            battery_current_a=battery.current_a,
            battery_remaining=battery.remaining,
            battery_consumed_mah=battery.consumed_mah,
            thrust_fraction=self.thrust_fraction(),
            airspeed_mps=self.airspeed_mps(),
            mission_seq=mission.current_seq,
            mission_total=len(mission.items),
            mission_state=ap.mission_state,
            gps=ap.latest.gps,
            imu=ap.latest.imu,
            baro=ap.latest.baro,
            mag=ap.latest.mag,
        )

    def thrust_fraction(self) -> float:
        """The thrust the autopilot commands, as a fraction of the airframe's maximum."""
        target = self.autopilot.target
        return 0.0 if target is None else target.thrust_n / self.airframe.max_thrust_n

    def airspeed_mps(self) -> float:
        """The true speed through the mean wind."""
        air = self.plant.state_view.vel_ned_mps - self.wind.mean_velocity_ned_mps()
        return math.sqrt(air[0] * air[0] + air[1] * air[1] + air[2] * air[2])

    def live_snapshot(self) -> VehicleSnapshot:
        """``snapshot()`` for encoding at once: the time, estimate and sensor samples are
        taken now, the rest (modes, health, battery, mission, truth) only if a stream asks,
        so the fast streams do not pay for it. Read it before the next ``cycle``."""
        self._sys_status_bits(self.time_s)  # on the same clock as ``snapshot`` keeps them
        return _LiveSnapshot(self)


class _LiveSnapshot(VehicleSnapshot):
    """A ``VehicleSnapshot`` whose status fields come from a full ``Simulator.snapshot``,
    built on first use (see ``Simulator.live_snapshot``)."""

    def __init__(self, sim: Simulator) -> None:  # the dataclass __init__ is bypassed
        ap = sim.autopilot
        self._sim = sim
        self.time_s = sim.time_s
        self.estimate = ap.last_estimate if ap.last_estimate is not None else ap.estimate
        self.home = sim.config.home
        latest = ap.latest
        self.gps, self.imu, self.baro, self.mag = latest.gps, latest.imu, latest.baro, latest.mag
        self.extras = {}

    @cached_property
    def full(self) -> VehicleSnapshot:
        return self._sim.snapshot()

    # VFR_HUD's own two (10 Hz): read without building the full snapshot.
    @cached_property
    def thrust_fraction(self) -> float:  # type: ignore[override]
        return self._sim.thrust_fraction()

    @cached_property
    def airspeed_mps(self) -> float:  # type: ignore[override]
        return self._sim.airspeed_mps()


_EAGER_FIELDS = {"time_s", "estimate", "home", "gps", "imu", "baro", "mag", "extras"}
_OWN_FIELDS = {"thrust_fraction", "airspeed_mps"}


def _from_full(name: str) -> property:
    return property(lambda self: getattr(self.full, name), doc=f"The full snapshot's {name}.")


# Every other field of the dataclass reads the full snapshot.
for _field in dataclasses.fields(VehicleSnapshot):
    if _field.name not in _EAGER_FIELDS | _OWN_FIELDS:
        setattr(_LiveSnapshot, _field.name, _from_full(_field.name))
