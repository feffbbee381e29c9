"""Atomic file writes: a reader never sees a half-written file or output folder, a failed
write leaves none."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from autorig.errors import InputError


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


#: Written into every output folder, so a rerun knows it may replace the folder.
OUTPUT_MARKER = ".autorig-output"
_OUR_MARKERS = (OUTPUT_MARKER, "report.json", "rigged.glb", "unposed.obj")


def check_output_dir(outdir: Path) -> None:
    """Raise :class:`InputError` unless ``outdir`` is absent, empty or an earlier autorig output
    (which a new one may replace): checked before any work, so a bad ``-o`` costs nothing."""
    if outdir.exists():
        if not outdir.is_dir():
            raise InputError(f"{outdir} exists and is not a folder")
        entries = list(outdir.iterdir())
        if entries and not any((outdir / m).exists() for m in _OUR_MARKERS):
            raise InputError(f"{outdir} exists and is not an autorig output folder; choose another -o")


@contextmanager
def atomic_output_dir(outdir: str | Path) -> Iterator[Path]:
    """Write a folder atomically: yields a temporary folder next to ``outdir``.

    On normal exit the temporary folder replaces ``outdir`` (an earlier autorig output
    there is replaced; any other non-empty folder is refused before anything is
    written). On an exception the temporary folder is removed and ``outdir`` is left
    as it was, so a failed run never leaves a half-written output.
    """
    import shutil

    outdir = Path(outdir).absolute()
    check_output_dir(outdir)
    parent = outdir.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.tmp-", dir=parent))
    try:
        yield tmp
        (tmp / OUTPUT_MARKER).write_text("written by autorig; a rerun with this folder as output replaces it\n")
        # mkdtemp/mkstemp create private (0700/0600) entries; give the result the
        # permissions an ordinary file written by this user would have.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        for f in tmp.rglob("*"):
            os.chmod(f, (0o777 if f.is_dir() else 0o666) & ~umask)
        swap_into_place(tmp, outdir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def swap_into_place(tmp: Path, dest: Path) -> None:
    """Put the finished folder ``tmp`` at ``dest`` (same parent folder): a folder already there is
    moved aside first and removed only after ``tmp`` took its place, so ``dest`` is never missing
    and never half-written."""
    import shutil

    if dest.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.absolute().parent))
        os.replace(dest, old / "x")
        os.replace(tmp, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, dest)


@contextmanager
def atomic_output_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path in ``path``'s folder; it replaces ``path`` on success only."""
    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
