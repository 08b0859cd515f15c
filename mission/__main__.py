"""``mission``: survey planning, mission upload and locust detection (in development)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mission", description=__doc__)
    parser.parse_args(argv)
    print("mission: no commands yet; survey planning and upload are being built.", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
