"""The output directory of a bench command (`hil run`, `hil faults`, `hil campaign` `--out`; the
directory `hil report` reads), checked before anything runs, so a path that cannot be one is a
one-line error, not an OS error's traceback from the first write after minutes of work."""

from __future__ import annotations

import os
import pathlib

from hil.wire.errors import UserError


def check_out_dir(path, flag: str = "--out") -> pathlib.Path:
    """`path` as a directory to write into: it may not exist yet (the command makes it), but no part
    of it may be a file, and the deepest part that exists must be writable. Raises UserError naming
    `flag` and the path otherwise; makes nothing."""
    path = pathlib.Path(path)
    for part in (path, *path.parents):
        if not part.exists():
            continue
        if not part.is_dir():
            what = "is a file" if part == path else f"has a file on its path ({part})"
            raise UserError(f"{flag} {path}: {what}, not a directory; give a directory (made if missing)")
        if not os.access(part, os.W_OK | os.X_OK):
            raise UserError(f"{flag} {path}: {part} is not writable")
        break
    return path

