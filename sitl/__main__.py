"""``sitl``: the simulated vehicle's command line."""

from __future__ import annotations

import argparse
import json
import sys

from flightstack.airframe import AirframeError, builtin_airframes, load_airframe


def _airframe(args: argparse.Namespace) -> int:
    frame = load_airframe(args.airframe)
    figures = {
        "name": frame.name,
        "mass_kg": frame.mass_kg,
        "hover_rotor_speed_radps": round(frame.hover_rotor_speed_radps, 1),
        "thrust_to_weight": round(frame.max_thrust_n / frame.weight_n, 3),
        "max_thrust_n": round(frame.max_thrust_n, 2),
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"{frame.name}: {frame.description}")
    print(f"  mass {frame.mass_kg} kg, inertia {frame.inertia_kgm2} kg m^2")
    print(
        f"  hover at {figures['hover_rotor_speed_radps']} rad/s per rotor, "
        f"thrust/weight {figures['thrust_to_weight']}"
    )
    return 0


def _airframes(args: argparse.Namespace) -> int:
    for name in builtin_airframes():
        print(f"{name:8} {load_airframe(name).description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser("airframe", help="validate an airframe file and summarise it")
    check.add_argument("airframe", help="built-in airframe name or path to a TOML file")
    check.add_argument("--json", action="store_true", help="print one JSON line")
    check.set_defaults(run=_airframe)
    listing = commands.add_parser("airframes", help="list the built-in airframes")
    listing.set_defaults(run=_airframes)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except AirframeError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
