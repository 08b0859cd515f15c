"""Airframes as declarative TOML files, validated, and their rotor geometry.

A file names the vehicle's mass and inertia, its rotors (X-frame geometry, thrust and drag
torque coefficients, motor time constants, speed limits) and its aerodynamic drag. Every
field is checked; an error names the file and the field. Built-in files live in
``flightstack/airframes/``; ``load_airframe("iris")`` finds them by name, any other argument is a
path to a user's own file.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

AIRFRAME_DIR = Path(__file__).parent / "airframes"
STANDARD_GRAVITY_MPS2 = 9.80665


class AirframeError(ValueError):
    """An airframe file is missing, unreadable, or has a missing or invalid field."""


@dataclass(frozen=True)
class Rotor:
    """One rotor: position of its hub in the body FRD frame and its spin direction.

    ``spin`` is +1 for a rotor turning counter-clockwise seen from above (its drag torque
    yaws the body clockwise, i.e. positive about FRD z) and -1 for clockwise.
    """

    position_frd_m: tuple[float, float, float]
    spin: int


@dataclass(frozen=True)
class Airframe:
    name: str
    description: str
    mass_kg: float
    inertia_kgm2: tuple[float, float, float]
    rotors: tuple[Rotor, ...]
    rotor_radius_m: float
    rotor_height_above_ground_m: float
    thrust_coefficient: float
    torque_coefficient: float
    rotor_inertia_kgm2: float
    rotor_speed_min_radps: float
    rotor_speed_max_radps: float
    motor_time_constant_up_s: float
    motor_time_constant_down_s: float
    linear_drag_nspm: tuple[float, float, float]
    quadratic_drag_ns2pm2: tuple[float, float, float]
    rotational_drag_nmspr: tuple[float, float, float]

    @property
    def weight_n(self) -> float:
        return self.mass_kg * STANDARD_GRAVITY_MPS2

    @property
    def hover_rotor_speed_radps(self) -> float:
        return math.sqrt(self.weight_n / (len(self.rotors) * self.thrust_coefficient))

    @property
    def max_thrust_n(self) -> float:
        return len(self.rotors) * self.thrust_coefficient * self.rotor_speed_max_radps**2

    def allocation_matrix(self) -> np.ndarray:
        """A with ``[T, τx, τy, τz] = A @ ω²``: collective thrust (N, along -z) and FRD torques."""
        rows = []
        for rotor in self.rotors:
            x, y, _ = rotor.position_frd_m
            kf, km = self.thrust_coefficient, self.torque_coefficient
            rows.append([kf, -y * kf, x * kf, rotor.spin * km])
        return np.array(rows).T


def quad_x_rotors(arm_length_m: float) -> tuple[Rotor, ...]:
    """PX4's quad X motor order: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW,
    4 rear-right CW."""
    a = arm_length_m / math.sqrt(2.0)
    return (
        Rotor((a, a, 0.0), +1),
        Rotor((-a, -a, 0.0), +1),
        Rotor((a, -a, 0.0), -1),
        Rotor((-a, a, 0.0), -1),
    )


FRAMES = {"quad_x": quad_x_rotors}


class _Fields:
    """Reads typed, range-checked fields from a TOML table, naming the field on error."""

    def __init__(self, table: dict[str, Any], where: str, prefix: str = "") -> None:
        self.table, self.where, self.prefix = table, where, prefix

    def _fail(self, key: str, problem: str) -> AirframeError:
        return AirframeError(f"{self.where}: field '{self.prefix}{key}' {problem}")

    def _get(self, key: str) -> Any:
        if key not in self.table:
            raise self._fail(key, "is missing")
        return self.table[key]

    def section(self, key: str) -> _Fields:
        value = self._get(key)
        if not isinstance(value, dict):
            raise self._fail(key, "must be a table")
        return _Fields(value, self.where, f"{self.prefix}{key}.")

    def text(self, key: str) -> str:
        value = self._get(key)
        if not isinstance(value, str) or not value:
            raise self._fail(key, f"must be a non-empty string (got {value!r})")
        return value

    def number(self, key: str, minimum: float = 0.0, strict: bool = True) -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self._fail(key, f"must be a number (got {value!r})")
        value = float(value)
        bad = not math.isfinite(value) or (value <= minimum if strict else value < minimum)
        if bad:
            relation = ">" if strict else ">="
            raise self._fail(key, f"must be finite and {relation} {minimum} (got {value})")
        return value

    def triple(self, key: str, strict: bool = True) -> tuple[float, float, float]:
        value = self._get(key)
        if not isinstance(value, list) or len(value) != 3:
            raise self._fail(key, f"must be a list of 3 numbers (got {value!r})")
        items = _Fields({f"{key}[{i}]": v for i, v in enumerate(value)}, self.where, self.prefix)
        x, y, z = (items.number(f"{key}[{i}]", strict=strict) for i in range(3))
        return (x, y, z)

    def reject_unknown(self, known: set[str]) -> None:
        for key in self.table:
            if key not in known:
                raise self._fail(key, "is not a known field (a typo?)")


_TOP = {"name", "description", "mass_kg", "inertia_kgm2", "rotors", "aerodynamics"}
_ROTORS = {
    "frame", "arm_length_m", "radius_m", "height_above_ground_m", "thrust_coefficient",
    "torque_coefficient", "inertia_kgm2", "speed_min_radps", "speed_max_radps",
    "time_constant_up_s", "time_constant_down_s",
}  # fmt: skip
_AERO = {"linear_drag_nspm", "quadratic_drag_ns2pm2", "rotational_drag_nmspr"}


def parse_airframe(table: dict[str, Any], where: str = "airframe") -> Airframe:
    """Build a validated ``Airframe`` from a parsed TOML table."""
    top = _Fields(table, where)
    top.reject_unknown(_TOP)
    rotors = top.section("rotors")
    rotors.reject_unknown(_ROTORS)
    aero = top.section("aerodynamics")
    aero.reject_unknown(_AERO)

    frame = rotors.text("frame")
    if frame not in FRAMES:
        raise AirframeError(
            f"{where}: field 'rotors.frame' must be one of {sorted(FRAMES)} (got {frame!r})"
        )
    inertia = top.triple("inertia_kgm2")
    jx, jy, jz = inertia
    if jx + jy < jz or jy + jz < jx or jz + jx < jy:
        raise AirframeError(f"{where}: field 'inertia_kgm2' violates the triangle inequality")
    speed_min = rotors.number("speed_min_radps", strict=False)
    speed_max = rotors.number("speed_max_radps")
    if speed_max <= speed_min:
        raise AirframeError(
            f"{where}: field 'rotors.speed_max_radps' must exceed 'rotors.speed_min_radps'"
        )
    airframe = Airframe(
        name=top.text("name"),
        description=top.text("description") if "description" in table else "",
        mass_kg=top.number("mass_kg"),
        inertia_kgm2=inertia,
        rotors=FRAMES[frame](rotors.number("arm_length_m")),
        rotor_radius_m=rotors.number("radius_m"),
        rotor_height_above_ground_m=rotors.number("height_above_ground_m", strict=False),
        thrust_coefficient=rotors.number("thrust_coefficient"),
        torque_coefficient=rotors.number("torque_coefficient"),
        rotor_inertia_kgm2=rotors.number("inertia_kgm2", strict=False),
        rotor_speed_min_radps=speed_min,
        rotor_speed_max_radps=speed_max,
        motor_time_constant_up_s=rotors.number("time_constant_up_s"),
        motor_time_constant_down_s=rotors.number("time_constant_down_s"),
        linear_drag_nspm=aero.triple("linear_drag_nspm", strict=False),
        quadratic_drag_ns2pm2=aero.triple("quadratic_drag_ns2pm2", strict=False),
        rotational_drag_nmspr=aero.triple("rotational_drag_nmspr", strict=False),
    )
    if airframe.max_thrust_n <= airframe.weight_n:
        raise AirframeError(
            f"{where}: the rotors cannot lift the vehicle: max thrust "
            f"{airframe.max_thrust_n:.2f} N <= weight {airframe.weight_n:.2f} N "
            "(check 'rotors.thrust_coefficient', 'rotors.speed_max_radps', 'mass_kg')"
        )
    return airframe


def builtin_airframes() -> list[str]:
    return sorted(p.stem for p in AIRFRAME_DIR.glob("*.toml"))


def load_airframe(name_or_path: str | Path) -> Airframe:
    """Load a built-in airframe by name (``"iris"``, ``"x500"``) or a TOML file by path."""
    path = Path(name_or_path)
    if not path.suffix and (AIRFRAME_DIR / f"{path.name}.toml").exists():
        path = AIRFRAME_DIR / f"{path.name}.toml"
    if not path.is_file():
        raise AirframeError(
            f"airframe {str(name_or_path)!r} is neither a file nor a built-in airframe "
            f"({', '.join(builtin_airframes())})"
        )
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise AirframeError(f"{path}: not valid TOML: {exc}") from exc
    return parse_airframe(table, where=str(path))
