"""Render a survey report (report.html) to PNG in a real headless browser (Chromium).

    python tools/render_report.py survey_out/report.html [-o report.png] [--width 1280]
        [--height 2000] [--browser /usr/bin/chromium] [--timeout 60]

The browser runs with networking off (no component updates, no sync, a throw-away
profile), so a page that needed the network would render broken: this also checks that
the report opens offline. Exit 1 with one line on stderr if the browser is missing, fails
or writes no PNG. The last line is one JSON object (png, bytes, width, height, seconds).
"""

from __future__ import annotations

import argparse
import json
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEFAULT_BROWSER = "/usr/bin/chromium"


class RenderError(RuntimeError):
    pass


def find_browser(path: str | None = None) -> str | None:
    for candidate in (path, DEFAULT_BROWSER, "chromium", "chromium-browser"):
        if candidate and (Path(candidate).is_file() or shutil.which(candidate)):
            return str(Path(candidate)) if Path(candidate).is_file() else shutil.which(candidate)
    return None


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        raise RenderError(f"{path} is not a PNG")
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


def render(
    html: Path,
    png: Path,
    width: int = 1280,
    height: int = 2000,
    browser: str | None = None,
    timeout_s: float = 60.0,
) -> dict[str, object]:
    """Screenshot ``html`` into ``png`` with headless Chromium; the figures of the result."""
    exe = find_browser(browser)
    if exe is None:
        raise RenderError(f"no Chromium found (looked for {browser or DEFAULT_BROWSER})")
    if not html.is_file():
        raise RenderError(f"no such report: {html}")
    png.parent.mkdir(parents=True, exist_ok=True)
    if png.exists():
        png.unlink()
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="render-report-") as profile:
        command = [
            exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run",
            "--disable-dev-shm-usage", f"--user-data-dir={profile}",
            f"--screenshot={png.resolve()}", f"--window-size={width},{height}",
            html.resolve().as_uri(),
        ]  # fmt: skip
        try:
            done = subprocess.run(
                command, capture_output=True, timeout=timeout_s, stdin=subprocess.DEVNULL
            )
        except subprocess.TimeoutExpired:
            raise RenderError(f"{exe} did not finish within {timeout_s:g} s") from None
    if not png.is_file() or png.stat().st_size == 0:
        tail = done.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
        raise RenderError(f"{exe} wrote no screenshot (exit {done.returncode}): {tail[0]}")
    w, h = png_size(png)
    return {
        "png": str(png),
        "bytes": png.stat().st_size,
        "width": w,
        "height": h,
        "seconds": round(time.monotonic() - started, 2),
        "browser": exe,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", type=Path, help="report.html (or its folder)")
    parser.add_argument("-o", "--out", type=Path, help="PNG to write (default: beside it)")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=2000)
    parser.add_argument("--browser", default=None, help=f"browser (default {DEFAULT_BROWSER})")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds")
    args = parser.parse_args(argv)
    html = args.html / "report.html" if args.html.is_dir() else args.html
    png = args.out or html.with_suffix(".png")
    try:
        figures = render(html, png, args.width, args.height, args.browser, args.timeout)
    except (RenderError, OSError) as exc:
        print(f"render_report: error: {exc}", file=sys.stderr)
        return 1
    print(f"{html} -> {figures['png']}: {figures['width']}x{figures['height']} px, "
          f"{figures['bytes']} bytes in {figures['seconds']} s")  # fmt: skip
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
