"""``autorig rig a.fbx b.obj some_folder/ -o OUT/``: rig many inputs, one subfolder each.

* Inputs are files and folders; a folder contributes its files with a mesh extension
  (:data:`autorig.io.validate.SUPPORTED_EXTENSIONS`, not recursive). Other files in a
  folder are left out, except that a folder's files with unknown extensions that are
  not a mesh's companions (materials, textures, glTF buffers) get a row ``unsupported``
  in the summary, so nothing is dropped silently. A file named on the command line is
  always an input: an unsupported one fails like any unreadable input.
* ``OUT/<name>/`` per input, ``<name>`` its file name without the extension (with the
  extension too where two inputs share a stem); each written atomically as by a single
  ``autorig rig``.
* A subfolder already finished (it has its ``report.json``) is skipped unless
  ``--overwrite``; its row is rebuilt from that report.
* ``--jobs N`` worker processes (spawned), each loading the networks once.
* ``OUT/summary.csv``: input, output, status, verdict, score, vertices, seconds, warnings, error;
  rewritten after every input (on a batch so large that a rewrite takes long, once 10x its cost
  has passed) and at the end, so an interrupted batch leaves a true summary of what it did.
  ``verdict`` and ``score`` are the self-check's (:mod:`autorig.selfcheck`): ``good``, ``check``
  or ``failed``, empty for an input that was not rigged.
* A failed input is recorded and the batch goes on; the exit code is 1 when any failed
  (with ``--strict``, also when a rig's verdict is ``failed``).
"""
from __future__ import annotations

import csv
import io
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

#: Files that accompany a mesh in a folder (OBJ materials, textures, glTF buffers): not inputs.
COMPANION_EXTENSIONS = (".mtl", ".bin", ".png", ".jpg", ".jpeg", ".tga", ".bmp", ".tif", ".tiff", ".dds",
                        ".webp", ".ktx2", ".exr", ".hdr", ".txt", ".md", ".json", ".csv", ".yaml", ".yml")
SUMMARY = "summary.csv"


@dataclass
class Row:
    """One line of summary.csv."""

    input: str
    output: str
    status: str  # ok | failed | skipped (finished earlier) | unsupported (left out of a folder)
    verdict: str = ""  # the self-check's good | check | failed ("" when not rigged)
    score: float | None = None
    vertices: int | None = None
    seconds: float | None = None
    warnings: str = ""  # the warnings, " | "-separated
    error: str = ""


@dataclass
class Task:
    input: str
    output: str


def is_batch(inputs: list[str]) -> bool:
    """A batch is more than one input, or a folder; one file keeps ``-o`` as its own folder."""
    return len(inputs) != 1 or Path(inputs[0]).is_dir()


def collect(inputs: list[str], outdir: Path) -> tuple[list[Task], list[Row]]:
    """Tasks for every input, and rows for what a folder holds but autorig cannot read."""
    from autorig.errors import InputError
    from autorig.io.validate import SUPPORTED_EXTENSIONS

    files: list[Path] = []
    unsupported: list[Path] = []
    for s in inputs:
        p = Path(s)
        if p.is_dir():
            for f in sorted(p.iterdir()):
                if f.name.startswith(".") or not f.is_file():
                    continue
                ext = f.suffix.lower()
                if ext in SUPPORTED_EXTENSIONS:
                    files.append(f)
                elif ext not in COMPANION_EXTENSIONS:
                    unsupported.append(f)
        else:
            files.append(p)  # a missing file fails in the worker, one row, like a corrupt one
    if not files and not unsupported:
        raise InputError("no mesh files among the inputs (" + ", ".join(inputs) + ")")
    seen: dict[Path, int] = {}
    unique = []
    for f in files:  # the same file named twice (a.obj and ./a.obj) is rigged once
        k = f.resolve()
        if k not in seen:
            seen[k] = 1
            unique.append(f)
    names = output_names(unique)
    tasks = [Task(str(f), str(outdir / n)) for f, n in zip(unique, names)]
    rows = [Row(str(f), "", "unsupported", error=f"{f.name}: unsupported format {f.suffix.lower()!r}; expected "
                f"one of {', '.join(SUPPORTED_EXTENSIONS)}") for f in unsupported]
    return tasks, rows


def output_names(files: list[Path]) -> list[str]:
    """Subfolder names: the stem, or stem + extension where stems collide, then ``-2``, ``-3``..."""
    stems = [f.stem for f in files]
    out, used = [], set()
    for f, s in zip(files, stems):
        name = s if stems.count(s) == 1 else f"{s}_{f.suffix.lower().lstrip('.')}"
        base, k = name, 2
        while name in used or name in ("", SUMMARY):
            name, k = f"{base}-{k}", k + 1
        used.add(name)
        out.append(name)
    return out


def finished_row(task: Task) -> Row | None:
    """The row of a subfolder a previous run finished, or None."""
    from autorig.io.atomic import OUTPUT_MARKER

    out = Path(task.output)
    rep = out / "report.json"
    if not ((out / OUTPUT_MARKER).is_file() and rep.is_file()):
        return None
    try:
        r = json.loads(rep.read_text())
        sc = r.get("selfcheck") or {}
        return Row(task.input, task.output, "skipped", sc.get("verdict") or "", sc.get("score"),
                   (r.get("mesh") or {}).get("vertices"),
                   (r.get("timings_s") or {}).get("total"), " | ".join(r.get("warnings") or []),
                   "finished earlier (--overwrite reruns it)")
    except (OSError, ValueError, AttributeError):
        return None  # an unreadable report: rig it again


def write_summary(path: Path, rows: list[Row]) -> None:
    """summary.csv, atomically, in input order."""
    from autorig.io.atomic import atomic_output_file

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f.name for f in fields(Row)])
    for r in rows:
        d = asdict(r)
        d["seconds"] = "" if r.seconds is None else f"{r.seconds:.3f}"
        d["vertices"] = "" if r.vertices is None else int(r.vertices)
        d["score"] = "" if r.score is None else f"{r.score:.3f}"
        w.writerow([d[f.name] for f in fields(Row)])
    with atomic_output_file(path) as tmp:
        tmp.write_text(buf.getvalue())


def read_summary(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------------
# Workers
# ----------------------------------------------------------------------------------

_WORKER: dict = {}


def init_worker(options: dict, child: bool = False) -> None:
    """Once per worker process: the pipeline and its networks.

    In a child (``child``), Ctrl-C is the parent's to handle (it stops the pool), and
    SIGTERM unwinds like an exception, so a half-written output folder is removed.
    """
    if child:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, _exit_on_term)
    from autorig.pipeline import Pipeline

    pipe = Pipeline(weights=options["weights"], device=options["device"], max_vertices=options["max_vertices"],
                    resolution=options["resolution"], threads=options["threads"],
                    overlap=options.get("overlap", True), second_try=options.get("second_try", True))
    _WORKER.update(options=options, pipeline=pipe)
    try:
        _ = pipe.models  # networks load here, before the first mesh, not inside its timing
    except Exception as e:  # noqa: BLE001 - reported with the first task
        _WORKER["load_error"] = e


def _exit_on_term(signum, frame) -> None:
    raise SystemExit(128 + signum)


def rig_one(task: Task) -> Row:
    """Rig one input with this worker's pipeline; every failure becomes a row, never an exception."""
    from autorig.commands.rig_folder import rig_to_folder
    from autorig.errors import AutorigError, one_line

    t0 = time.perf_counter()
    o = _WORKER["options"]
    try:
        if "load_error" in _WORKER:
            raise _WORKER["load_error"]
        result, _, _ = rig_to_folder(task.input, task.output, formats=o["formats"], up_axis=o["up_axis"],
                                     pipeline=_WORKER["pipeline"], title=o.get("title"),
                                     compress=o.get("compress"))
    except (AutorigError, OSError, ValueError) as e:
        return Row(task.input, task.output, "failed", seconds=time.perf_counter() - t0, error=one_line(e))
    except Exception as e:  # noqa: BLE001 - a bug on one input must not end the batch
        return Row(task.input, task.output, "failed", seconds=time.perf_counter() - t0,
                   error=f"internal error: {type(e).__name__}: {one_line(e)}")
    sc = result.selfcheck
    return Row(task.input, task.output, "ok", "" if sc is None else sc.verdict.verdict,
               None if sc is None else float(sc.verdict.score), int(result.stats.vertices),
               time.perf_counter() - t0, " | ".join(result.warnings))


# ----------------------------------------------------------------------------------
# The batch
# ----------------------------------------------------------------------------------


def run_batch(inputs: list[str], outdir: str | Path, options: dict, jobs: int = 1, overwrite: bool = False,
              progress: bool = True, runner=None) -> tuple[list[Row], Path]:
    """Rig every input into ``outdir/<name>/``; returns the rows (input order) and summary.csv's path.

    ``runner(todo, options, record, note)``, when given, rigs the tasks still to do in place of
    the local workers (``autorig.commands.rig_ray``): ``record(row)`` for every task, ``note(line)``
    for a line on stderr that keeps clear of the progress bar.
    """
    from tqdm import tqdm

    from autorig.errors import InputError
    from autorig.io.atomic import OUTPUT_MARKER

    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"{outdir} exists and is not a folder")
    if (outdir / OUTPUT_MARKER).exists():
        raise InputError(f"{outdir} is one rig's output folder; give a batch its own -o")
    tasks, extra = collect(inputs, outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, Row] = {}
    todo: list[Task] = []
    for t in tasks:
        done = None if overwrite else finished_row(t)
        if done is not None:
            rows[t.output] = done
        else:
            todo.append(t)
    order = [t.output for t in tasks]
    summary = outdir / SUMMARY

    cost = {"last_end": 0.0, "seconds": 0.0}

    def flush(force: bool = True) -> None:
        # Each rewrite costs time in proportion to the rows (seconds at 50,000), so on a large
        # batch it waits until 10x its own cost has passed: at most a tenth of the driver's time.
        now = time.perf_counter()
        if not force and now - cost["last_end"] < 10.0 * cost["seconds"]:
            return
        write_summary(summary, [rows[k] for k in order if k in rows] + extra)
        cost["last_end"] = time.perf_counter()
        cost["seconds"] = cost["last_end"] - now

    flush()
    bar = tqdm(total=len(todo), unit="mesh", desc="rigging", file=sys.stderr, disable=not progress or not todo,
               dynamic_ncols=True)

    def record(row: Row) -> None:
        rows[row.output] = row
        if row.status == "failed":
            msg = row.error if Path(row.input).name in row.error else f"{row.input}: {row.error}"
            bar.write(f"autorig: error: {msg}", file=sys.stderr)
        bar.update(1)
        flush(force=False)

    try:
        if runner is not None:
            if todo:
                runner(todo, options, record, lambda line: bar.write(line, file=sys.stderr))
        elif jobs <= 1 or len(todo) <= 1:
            init_worker(options)
            for t in todo:
                record(rig_one(t))
        else:
            _run_pool(todo, options, jobs, record)
    finally:
        bar.close()
        flush()
    return [rows[k] for k in order] + extra, summary


def _run_pool(todo: list[Task], options: dict, jobs: int, record) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # spawn, not fork: torch's thread pools and the parent's state do not survive a fork.
    ex = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=mp.get_context("spawn"),
                             initializer=init_worker, initargs=(options, True))
    futures = {ex.submit(rig_one, t): t for t in todo}
    pending = set(futures)
    try:
        for f in as_completed(futures):
            pending.discard(f)
            t = futures[f]
            try:
                row = f.result()
            except BrokenProcessPool:
                row = Row(t.input, t.output, "failed", error="the worker process died (crash or out of memory)")
            record(row)
    except BaseException:
        # Ctrl-C (or a bug here): stop now rather than after the running rigs. The workers
        # clean up their half-written folders on SIGTERM (init_worker).
        for f in pending:
            f.cancel()
        for proc in list((getattr(ex, "_processes", None) or {}).values()):
            if proc.is_alive():
                proc.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def worker_threads(jobs: int, threads: int | None) -> int:
    """torch threads per worker: ``--threads`` if given, else the cores shared out, at least 1."""
    if threads:
        return int(threads)
    cores = os.cpu_count() or 1
    return max(1, (cores - 1) // max(jobs, 1)) if jobs <= 1 else max(1, cores // jobs)
