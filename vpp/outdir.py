"""Output folders that are either complete or untouched.

Every command writes only into its ``--out`` folder, and bad input must leave nothing behind.
:func:`staged_output` gives the command a hidden staging folder beside ``out``; when the block
finishes, the staged files are moved into ``out`` (created if needed); when it raises, the staging
folder is deleted and ``out`` is as it was. :func:`check_out` refuses an ``--out`` that cannot be
written (a file where the folder should be, or under a file) before any work is done.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from vpp.errors import VppError


def check_out(out: str | Path, folder: bool = True, label: str = "--out") -> None:
    """Raise :class:`VppError` when ``out`` cannot be written as a folder (``folder``) or a file:
    a file is where the folder should be, a folder where the file should be, or one of its parents
    is a file. ``label`` names ``out`` in the message: the command's flag, or what a library
    call's argument is ("output folder")."""
    out = Path(out)
    if folder and out.exists() and not out.is_dir():
        raise VppError(f"{label} {out}: a file of that name exists; the output is a folder")
    if not folder and out.is_dir():
        raise VppError(f"{label} {out}: is a folder; the output is a file: give its name")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise VppError(f"{label} {out}: {parent} is a file, not a folder")
            break
    else:
        parent = Path(".")
    # the nearest existing folder must take a new one (a read-only disk, no permission, /proc)
    where = out if out.is_dir() else parent
    try:
        shutil.rmtree(tempfile.mkdtemp(prefix=".vpp-write-check-", dir=where))
    except OSError as exc:
        raise VppError(f"{label} {out}: cannot write in {where} ({exc.strerror or type(exc).__name__})") from None


@contextmanager
def staged_output(out: str | Path, replaces: tuple[str, ...] = (), label: str = "--out") -> Iterator[Path]:
    """Yield a staging folder; on success move its content into ``out``. ``replaces``: name
    patterns (``"setup-*"``) of what this output consists of: entries of ``out`` that match one
    and that the new output does not have are removed (an earlier run's, which would otherwise
    sit beside the new output as if they were part of it). ``label``: as :func:`check_out`'s."""
    check_out(out, label=label)
    out = Path(out)
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    try:
        yield stage
        out.mkdir(parents=True, exist_ok=True)
        new = {item.name for item in stage.iterdir()}
        for old in out.iterdir():
            if old.name not in new and any(fnmatch.fnmatch(old.name, p) for p in replaces):
                if old.is_dir() and not old.is_symlink():
                    shutil.rmtree(old)
                else:
                    old.unlink()
        for item in stage.iterdir():
            target = out / item.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(item, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
