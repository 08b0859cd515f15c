"""The survey's report folder: what a run writes there, and making room for a new run.

A new run into the folder of an earlier one replaces that run's products, so that no
figure of an old flight can end up in the new report (a failed run reports on what it
flew, not on what the folder held). Only the names a survey writes are removed, and only
from a folder a survey has used (its ``RUN_MARKER`` or its ``summary.json``): a folder of
somebody else's files with a clashing name is refused, not emptied.
"""

from __future__ import annotations

import shutil
from pathlib import Path

#: Written first by every run: the folder is a survey's even if the run was killed.
RUN_MARKER = ".flightstack-survey"
#: Everything a run writes in its folder (files and folders).
PRODUCTS = (
    "area.geojson",
    "detections",
    "detections.csv",
    "detections.geojson",
    "detections.kml",
    "detections_map.png",
    "figures",
    "flight",
    "frames",
    "report.html",
    "summary.json",
    "survey_plan.geojson",
    "survey_plan.kml",
    "vehicle",
)


class OutDirError(ValueError):
    """A folder the survey must not write to; the message says why."""


def prepare_out_dir(out: Path) -> list[str]:
    """Create ``out`` or clear an earlier run's products from it; the names removed.

    Raises ``OutDirError`` when the folder cannot be written or holds files with the
    products' names that no survey wrote."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutDirError(f"cannot create {out}: {exc.strerror or exc}") from None
    present = [name for name in PRODUCTS if (out / name).exists()]
    if present and not ((out / RUN_MARKER).exists() or (out / "summary.json").is_file()):
        raise OutDirError(
            f"{out} holds {', '.join(present)} from something other than a survey: "
            "choose an empty or new folder"
        )
    try:
        for name in present:
            path = out / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        (out / RUN_MARKER).write_text("a flightstack survey report folder\n")
    except OSError as exc:
        raise OutDirError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return present
