"""Files that appear whole or not at all: the one home of the write-then-rename pattern.

A reader (a second process, a resumed fleet run, a crashed run's successor) never sees half a
file: :func:`atomic_path` hands out a hidden, unique temporary name beside the target and
renames it onto the target (``os.replace``, atomic on one file system) only when the writer
finished; on any error the temporary file is removed. :func:`atomic_folder` does the same for
a folder written in one go (a cached data set), replacing an older folder of that name.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temporary_name(path: Path, *, stem: str | None = None, suffix: str = ".tmp") -> Path:
    """``.{stem}.{32 hex digits}{suffix}`` beside ``path`` (``stem`` default: its name)."""
    return path.with_name(f".{stem if stem is not None else path.name}.{uuid.uuid4().hex}"
                          f"{suffix}")


@contextmanager
def atomic_path(path: str | Path, *, stem: str | None = None, suffix: str = ".tmp",
                fsync: bool = False) -> Iterator[Path]:
    """Yield a temporary path (:func:`temporary_name`) to write ``path`` under; when the block
    ends without an error it is renamed onto ``path`` (after ``os.fsync`` where ``fsync``: the
    bytes on disk before the name), else removed and the error raised again."""
    out = Path(path)
    tmp = temporary_name(out, stem=stem, suffix=suffix)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_folder(folder: str | Path) -> Iterator[Path]:
    """Yield ``{folder}.tmp`` to write a whole folder into (emptied first: a killed run's is
    stale); when the block ends without an error, an existing ``folder`` is removed and the
    new one renamed onto it, else the temporary folder is removed."""
    out = Path(folder)
    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        yield tmp
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
