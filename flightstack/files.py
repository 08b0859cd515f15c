"""Writing files so that a crash loses nothing already written and never leaves half a file."""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO


def write_atomically(path: str | os.PathLike[str], data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8) to ``path``: readers, and a crash, see either the old
    file or the whole new one. The bytes go to ``NAME.part`` beside it, are synced, then
    renamed over ``path``; on failure the part file is removed and ``OSError`` raised."""
    final = Path(path)
    part = final.with_name(final.name + ".part")
    try:
        with open(part, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(part, final)
    except BaseException:
        part.unlink(missing_ok=True)
        raise


def append_line_durably(handle: IO[str], line: str) -> None:
    """Append ``line`` and a newline to the open text file ``handle`` and sync it to disk."""
    handle.write(line + "\n")
    handle.flush()
    os.fsync(handle.fileno())
