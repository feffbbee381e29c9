"""``autorig rig INPUTS... -o OUT --ray [ADDRESS]``: a batch rigged on a Ray cluster.

The batch is :func:`autorig.commands.rig_batch.run_batch`'s: the same subfolders,
summary.csv, skipping of finished folders, progress bar and exit codes; only the
workers differ. Each Ray worker is an actor that loads the networks once
(:func:`autorig.commands.rig_batch.init_worker`) and rigs one input at a time
(:func:`~autorig.commands.rig_batch.rig_one`), so a row is the row ``--jobs`` writes.

Paths go to the workers as given, so the inputs and ``-o`` must be visible at the
same paths on every node (shared storage). With ``--ray-transfer`` the driver instead
reads each input (and the materials, textures and buffers it names) and sends the
bytes; the worker rigs into a local temporary folder and sends the finished folder
back, which the driver writes atomically under ``-o``.

A worker that dies mid-rig (killed, out of memory, node lost) has its input given to a
fresh worker once (:func:`autorig.ray_pool.run_on_actors`); a second loss is a failed
row. Ray is imported only when ``--ray`` is used.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import tempfile
from pathlib import Path

from autorig.commands.rig_batch import COMPANION_EXTENSIONS


def add_ray_options(p: argparse.ArgumentParser) -> None:
    from autorig.ray_pool import add_ray_options as add

    add(p, task="rig the batch", transfer=True,
        address_help="Put it after the inputs or write --ray=ADDRESS. Inputs and -o must be on storage every "
                     "node sees, unless --ray-transfer")


def check_ray_options(args) -> None:
    """Usage errors of the ``--ray`` options (before anything is read); needs the extra."""
    from autorig.errors import UsageError
    from autorig.ray_pool import ray_option_error, require_ray

    def swallowed(address: str) -> bool:  # an input taken as the address
        return "://" not in address and address not in ("auto", "local") and Path(address).exists()

    err = ray_option_error(args, local_option="--jobs" if getattr(args, "jobs", 1) != 1 else None,
                           swallowed=swallowed)
    if err:
        raise UsageError(err)
    if getattr(args, "ray", None) is not None:
        require_ray()


def ray_threads(cpus_per_worker: float, threads: int | None) -> int:
    """torch threads per Ray worker: ``--threads``, else its reserved CPUs (at least 1)."""
    return int(threads) if threads else max(1, int(cpus_per_worker))


# ----------------------------------------------------------------------------------
# The worker
# ----------------------------------------------------------------------------------


class RigWorker:
    """One Ray actor: the networks loaded once, then one input per call."""

    def __init__(self, options: dict):
        from autorig.commands.rig_batch import init_worker

        init_worker(options)

    def ready(self) -> str:
        from autorig.ray_pool import host_tag

        return host_tag()

    def rig(self, task: dict) -> dict:
        """Rig ``task['path']`` into ``task['out_path']`` (absolute paths every node sees); the row
        as a dict, naming the input and output as the driver was given them (``input``, ``output``)."""
        from dataclasses import asdict

        from autorig.commands.rig_batch import Task, rig_one

        row = rig_one(Task(task["path"], task["out_path"]))
        _as_given(row, task, task["path"])
        if row.status == "ok":
            _point_report_at(Path(task["out_path"]) / "report.json", task["path"], task["input"])
        return asdict(row)

    def rig_bytes(self, task: dict, files: dict[str, bytes]) -> tuple[dict, dict[str, bytes]]:
        """Rig an input sent as bytes: ``files`` maps paths relative to the input's folder
        (the input itself is ``task['name']``) to their bytes. Returns the row, with the
        driver's paths in it, and the output folder's files (relative path -> bytes)."""
        from dataclasses import asdict

        from autorig.commands.rig_batch import Task, rig_one

        with tempfile.TemporaryDirectory(prefix="autorig-ray-") as td:
            src = Path(td) / "in"
            src.mkdir()
            for rel, data in files.items():
                dest = _inside(src, rel)
                dest.parent.mkdir(parents=True, exist_ok=True)
                dest.write_bytes(data)
            here = src / task["name"]
            out = Path(td) / "out" / "rig"
            row = rig_one(Task(str(here), str(out)))
            _as_given(row, task, str(here))
            back: dict[str, bytes] = {}
            if row.status == "ok":
                _point_report_at(out / "report.json", str(here), task["input"])
                from autorig.io.atomic import OUTPUT_MARKER

                for f in sorted(out.rglob("*")):
                    if f.is_file() and f.name != OUTPUT_MARKER:
                        back[f.relative_to(out).as_posix()] = f.read_bytes()
            return asdict(row), back


def _as_given(row, task: dict, path: str) -> None:
    """The row names the input and output as the driver was given them, in its messages too,
    as ``--jobs``'s rows do (the worker saw ``path``: absolute, or its own copy)."""
    row.input, row.output = task["input"], task["output"]
    row.error = row.error.replace(path, task["input"])
    row.warnings = row.warnings.replace(path, task["input"])


def _inside(root: Path, rel: str) -> Path:
    """``root / rel``, refusing names that would leave ``root``."""
    p = (root / rel).resolve()
    if p != root.resolve() and root.resolve() not in p.parents:
        raise ValueError(f"refusing a transferred file outside the input folder: {rel}")
    return p


def _point_report_at(report: Path, worker_path: str, driver_path: str) -> None:
    """report.json names the input as the driver knows it, not the worker's temporary copy."""
    import json

    if not report.is_file():
        return
    r = json.loads(report.read_text())
    if r.get("input") == worker_path:
        r["input"] = driver_path
        report.write_text(json.dumps(r, indent=2))


# ----------------------------------------------------------------------------------
# What --ray-transfer sends: the input and the companion files it names
# ----------------------------------------------------------------------------------

_NAME = re.compile(rb"[^\x00-\x1f\"'<>|*?/\\]{1,255}\.(?:" + b"|".join(
    re.escape(e.lstrip(".")).encode() for e in COMPANION_EXTENSIONS) + rb")(?![A-Za-z0-9])", re.IGNORECASE)
_PLAIN_TAIL = re.compile(r"[\w\-.()%+~\[\] ]+$")
_TEXT_COMPANIONS = (".mtl", ".gltf")


def referenced_names(data: bytes) -> set[str]:
    """File names (no folders, lower case) with a companion extension that ``data`` mentions:
    an OBJ's ``mtllib``, an MTL's maps, a glTF's buffer and image URIs, an FBX's texture paths."""
    from urllib.parse import unquote

    out = set()
    for m in _NAME.finditer(data):
        s = unquote(m.group(0).decode("utf-8", "replace")).strip()
        out.add(s.lower())
        # "map_Kd skin.png", "mtllib a.mtl": the name follows a keyword; in a binary file
        # (FBX, GLB) the bytes before a name may be anything printable.
        out.update(x.lower() for x in s.split() if "." in x)
        if " " in s:
            out.add(s.split(" ", 1)[1].lower())
        tail = _PLAIN_TAIL.search(s)
        if tail:
            out.add(tail.group(0).strip().lower())
    return out


class CompanionIndex:
    """The companion files under each input folder (two levels down), read once per folder."""

    def __init__(self, depth: int = 2):
        self.depth = depth
        self._by_folder: dict[Path, dict[str, list[str]]] = {}

    def files(self, folder: Path) -> dict[str, list[str]]:
        """lower-case file name -> paths relative to ``folder``."""
        folder = folder.resolve()
        if folder not in self._by_folder:
            found: dict[str, list[str]] = {}
            base = len(folder.parts)
            for dirpath, dirnames, filenames in os.walk(folder):
                if len(Path(dirpath).parts) - base >= self.depth:
                    dirnames[:] = []
                dirnames[:] = [d for d in dirnames if not d.startswith(".")]
                for f in filenames:
                    if Path(f).suffix.lower() in COMPANION_EXTENSIONS:
                        rel = (Path(dirpath) / f).relative_to(folder).as_posix()
                        found.setdefault(f.lower(), []).append(rel)
            self._by_folder[folder] = found
        return self._by_folder[folder]

    def payload(self, input_path: str) -> dict[str, bytes]:
        """The bytes to send for one input: the input, and the companions it (or its MTL) names.
        An unreadable input sends nothing, and the worker fails on it as ``--jobs`` would."""
        p = Path(input_path)
        try:
            data = p.read_bytes()
        except OSError:
            return {}
        files = {p.name: data}
        if p.suffix.lower() not in (".obj", ".gltf", ".fbx", ".glb"):
            return files
        index = self.files(p.parent)
        todo = [data]
        while todo:
            for name in referenced_names(todo.pop()):
                for rel in index.get(name, []):
                    if rel in files:
                        continue
                    try:
                        files[rel] = (p.parent / rel).read_bytes()
                    except OSError:
                        continue
                    if Path(rel).suffix.lower() in _TEXT_COMPANIONS:
                        todo.append(files[rel])
        return files


# ----------------------------------------------------------------------------------
# The driver
# ----------------------------------------------------------------------------------


def ray_runner(address: str | None, cpus_per_worker: float = 1.0, workers: int | None = None,
               transfer: bool = False):
    """A ``runner(todo, options, record)`` for :func:`~autorig.commands.rig_batch.run_batch`
    that rigs the tasks on Ray. It connects when called (so a batch with nothing to do never
    starts Ray) and ends a local instance it started."""

    def runner(todo, options: dict, record, note=None) -> None:
        from autorig.commands.rig_batch import Row
        from autorig.ray_pool import connect, run_on_actors, worker_count

        conn = connect(address)
        try:
            n = worker_count(conn.cpus, cpus_per_worker, workers, len(todo))
            index = CompanionIndex()

            def args_of(t):
                # Absolute: a worker's working folder is not the driver's.
                job = {"input": t.input, "output": t.output, "name": Path(t.input).name,
                       "path": os.path.abspath(t.input), "out_path": os.path.abspath(t.output)}
                return (job, index.payload(t.input)) if transfer else (job,)

            def on_result(t, value) -> None:
                if transfer:
                    row_d, files = value
                    row = Row(**row_d)
                    if row.status == "ok":
                        try:
                            _write_folder(Path(t.output), files)
                        except (OSError, ValueError) as e:
                            row = Row(t.input, t.output, "failed", seconds=row.seconds,
                                      error=f"writing the output sent back: {' '.join(str(e).split())}")
                else:
                    row = Row(**value)
                record(row)

            def on_retry(t, reason: str) -> None:
                _clean_partial(Path(t.output))
                if note is not None:
                    note(f"autorig: warning: {t.input}: {reason}; trying it once more on another worker")

            def on_lost(t, reason: str) -> None:
                _clean_partial(Path(t.output))
                record(Row(t.input, t.output, "failed", error=f"{Path(t.input).name}: {reason}"))

            run_on_actors(RigWorker, (options,), list(todo), "rig_bytes" if transfer else "rig", args_of,
                          on_result, on_lost, workers=n, num_cpus=cpus_per_worker, on_retry=on_retry,
                          on_abandon=lambda t: _clean_partial(Path(t.output)))
        finally:
            conn.close()

    return runner


def _write_folder(out: Path, files: dict[str, bytes]) -> None:
    """The folder a worker sent back, written atomically at ``out``."""
    from autorig.io.atomic import atomic_output_dir

    with atomic_output_dir(out) as tmp:
        for rel, data in files.items():
            dest = _inside(tmp, rel)
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)


def _clean_partial(out: Path) -> None:
    """Remove the temporary folders a killed worker left beside ``out`` (atomic_output_dir's
    ``.<name>.tmp-*``); they would otherwise stay in the batch folder."""
    for p in out.parent.glob(f".{out.name}.tmp-*"):
        shutil.rmtree(p, ignore_errors=True)
