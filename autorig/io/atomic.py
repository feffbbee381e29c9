"""Atomic file writes: a reader never sees a half-written file, a failed write leaves none."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    _atomic_write(Path(path), text, "w")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it into place."""
    _atomic_write(Path(path), data, "wb")


def _atomic_write(path: Path, payload, mode: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".part", dir=str(path.parent))
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(payload)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: Replaced last by :func:`update_dir_in_place`: a folder whose report.json is new is finished.
_LAST = "report.json"


@contextmanager
def update_dir_in_place(folder: str | Path) -> Iterator[Path]:
    """Rewrite some files of an existing folder without writing anything outside it.

    Yields a fresh hidden folder inside ``folder``; what the caller writes there replaces the
    entries of the same names in ``folder`` once the block ends without an error (each by one
    rename, report.json last; files the block did not write are kept). On an error the hidden
    folder is removed and ``folder`` is as it was. The viewer's re-rig writes through this:
    the server may write into the output folder only, and a failed re-rig must leave the old
    rig in place.
    """
    import shutil

    folder = Path(folder)
    tmp = Path(tempfile.mkdtemp(prefix=".autorig-update-", dir=folder))
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        names = sorted((p.name for p in tmp.iterdir()), key=lambda n: n == _LAST)
        trash = Path(tempfile.mkdtemp(prefix=".autorig-old-", dir=folder))
        for n in names:
            src, dst = tmp / n, folder / n
            for f in [src, *src.rglob("*")] if src.is_dir() else [src]:
                os.chmod(f, (0o777 if f.is_dir() else 0o666) & ~umask)
            if dst.is_dir() and not dst.is_symlink():
                os.replace(dst, trash / n)  # a folder (textures/) cannot be renamed over a full one
            os.replace(src, dst)
        shutil.rmtree(trash, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
