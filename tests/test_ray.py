"""The ``ray`` extra: ``autorig rig --ray`` and ``build_dataset.py --ray`` on a local Ray
instance (``ray.init(num_cpus=2)``, started by a fixture; the CLI joins it by address).

The batch checks compare with ``--jobs 2`` (the same summary rows and the same rigged.glb
bytes), kill a worker process mid-batch, and build configs/data/tiny.yaml on Ray against
the local build. Every test that needs Ray skips when the extra is not installed; the
companion-file and option checks run without it.
"""
from __future__ import annotations

import csv
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _rig_helpers import REPO, humanoid, write_obj
from conftest import HERMETIC_POSES

HERE = Path(__file__).resolve().parent
TINY = REPO / "configs" / "data" / "tiny.yaml"
FORMATS = ["--format", "glb,json"]


def _env(**extra) -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
                OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"), **extra)


def _cli(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "autorig", *map(str, args)], capture_output=True, text=True,
                          env=env or _env(), timeout=900, cwd=cwd)


def _rows(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {Path(r["input"]).name: r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance of 2 CPUs; its address, for the CLI to join."""
    ray = pytest.importorskip("ray")
    # Workers get the environment of the raylet that ray.init starts: this checkout first,
    # and tests/ for the actor of test_lost_items_are_retried_once.
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO), str(HERE)] + ([old] if old else []))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # Normal priority, as autorig.ray_pool.connect starts its local instances (Ray's default of
    # 15 starves the workers on a busy machine).
    os.environ.setdefault("RAY_worker_niceness", "0")
    try:
        ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False,
                 object_store_memory=200 * 2**20)
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """A folder: a plain OBJ, a textured OBJ + MTL + PNG, a garbage OBJ and an unsupported file."""
    from _look_fixtures import textured_parts, write_obj_mtl

    src = tmp_path_factory.mktemp("ray_batch") / "meshes"
    src.mkdir()
    walker = humanoid("walk", n=1800)
    write_obj(src / "walker.obj", walker.verts, walker.faces)
    parts, materials, images, _ = textured_parts(n=1500, pose="crouch")
    write_obj_mtl(src / "dressed.obj", parts, materials, images)
    (src / "garbage.obj").write_bytes(np.random.default_rng(0).bytes(6000))
    (src / "scan.xyz").write_text("1 2 3\n")
    return src


def _same_rows(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        for k in ("status", "verdict", "score", "vertices", "warnings", "error"):
            assert a[name][k] == b[name][k], (name, k, a[name][k], b[name][k])


def test_rig_ray_matches_jobs(cluster, mixed, tmp_path):
    """``--ray`` and ``--ray --ray-transfer`` give ``--jobs 2``'s rows (the self-check's verdict and score
    too) and rigged.glb bytes; a rerun skips.
    The ``--ray`` run names its paths relative to its working folder, which Ray's workers do not share."""
    jobs = _cli("rig", mixed, "-o", tmp_path / "jobs", "--jobs", "2", *FORMATS)
    here = Path(os.path.commonpath([mixed, tmp_path]))
    rel = {"src": os.path.relpath(mixed, here), "ray": os.path.relpath(tmp_path / "ray", here)}
    on_ray = _cli("rig", rel["src"], "-o", rel["ray"], "--ray", cluster, *FORMATS, cwd=here)
    sent = _cli("rig", mixed, "-o", tmp_path / "sent", f"--ray={cluster}", "--ray-transfer", *FORMATS)
    for p in (jobs, on_ray, sent):
        assert p.returncode == 1, p.stderr[-3000:]  # garbage.obj failed, the batch went on
        assert "Traceback" not in p.stderr and "garbage.obj" in p.stderr
    assert "rigging" in on_ray.stderr and "mesh/s" in on_ray.stderr  # the driver's tqdm bar
    want = _rows(tmp_path / "jobs")
    assert {n: r["status"] for n, r in want.items()} == {"walker.obj": "ok", "dressed.obj": "ok",
                                                        "garbage.obj": "failed", "scan.xyz": "unsupported"}
    for out in ("ray", "sent"):
        got = _rows(tmp_path / out)
        _same_rows(got, want)
        given = (Path(rel["ray"]), Path(rel["src"])) if out == "ray" else (tmp_path / out, mixed)
        assert got["walker.obj"]["output"] == str(given[0] / "walker")
        assert got["walker.obj"]["input"] == str(given[1] / "walker.obj")
        assert sorted(f.name for f in (tmp_path / out).iterdir()) == ["dressed", "summary.csv", "walker"]
        for name in ("walker", "dressed"):
            assert (tmp_path / out / name / "rigged.glb").read_bytes() == \
                (tmp_path / "jobs" / name / "rigged.glb").read_bytes(), (out, name)
            report = json.loads((tmp_path / out / name / "report.json").read_text())
            assert report["input"] == str(given[1] / f"{name}.obj")  # as given, not the worker's path
    # The texture went over with --ray-transfer: the GLB embeds it (and equals --jobs's above).
    assert json.loads((tmp_path / "sent" / "dressed" / "report.json").read_text())["look"]["images"] >= 1

    # A rerun of the finished inputs skips them (and, with nothing to do, never starts a worker).
    glb = tmp_path / "ray" / "walker" / "rigged.glb"
    stamp = glb.stat().st_mtime_ns
    again = _cli("rig", mixed / "walker.obj", mixed / "dressed.obj", "-o", tmp_path / "ray", "--ray", cluster,
                 *FORMATS)
    assert again.returncode == 0, again.stderr[-3000:]
    rows = _rows(tmp_path / "ray")
    assert rows["walker.obj"]["status"] == rows["dressed.obj"]["status"] == "skipped"
    assert rows["walker.obj"]["vertices"] == want["walker.obj"]["vertices"] and glb.stat().st_mtime_ns == stamp


def _ray_workers_rigging(root_pid: int) -> list[int]:
    """Processes under ``root_pid`` whose Ray title says they are in ``RigWorker.rig``."""
    def parent(pid: int) -> int:
        try:
            return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            return 0

    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            title = (d / "cmdline").read_bytes().split(b"\0")[0].strip()
        except OSError:
            continue
        if title.startswith(b"ray::RigWorker.rig"):
            p = int(d.name)
            while p > 1 and p != root_pid:
                p = parent(p)
            if p == root_pid:
                found.append(int(d.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the worker through /proc")
def test_killed_worker_has_its_input_retried(cluster, tmp_path):
    """SIGKILL one worker mid-rig: its input goes to a fresh worker, and the batch completes."""
    src = tmp_path / "meshes"
    src.mkdir()
    for i, pose in enumerate(("walk", "crouch", "tpose")):
        c = humanoid(pose, n=1200)
        write_obj(src / f"c{i}.obj", c.verts, c.faces)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "autorig", "rig", str(src), "-o", str(out), "--ray", cluster,
                             *FORMATS], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    deadline = time.time() + 600
    try:
        while killed is None and proc.poll() is None and time.time() < deadline:
            busy = _ray_workers_rigging(os.getpid())  # the fixture's Ray runs under this process
            if busy:
                os.kill(busy[0], signal.SIGKILL)
                killed = busy[0]
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert killed is not None, "no worker was caught rigging"
    assert proc.returncode == 0, stderr[-3000:]
    assert "trying it once more on another worker" in stderr and "Traceback" not in stderr
    rows = _rows(out)
    assert sorted(rows) == ["c0.obj", "c1.obj", "c2.obj"] and {r["status"] for r in rows.values()} == {"ok"}
    assert sorted(f.name for f in out.iterdir()) == ["c0", "c1", "c2", "summary.csv"]  # no half-written folder


def test_lost_items_are_retried_once(cluster, tmp_path):
    """run_on_actors: an item whose worker dies is tried once more; a second death reports it lost."""
    from _ray_actors import Flaky

    from autorig.ray_pool import run_on_actors

    items = ["a", "die-once:b", "c", "die-always:d", "e"]
    got, lost, retried = {}, {}, []
    run_on_actors(Flaky, (str(tmp_path),), items, "run", lambda x: (x,), got.__setitem__, lost.__setitem__,
                  workers=2, num_cpus=1, on_retry=lambda x, why: retried.append(x))
    assert got == {"a": "A", "die-once:b": "DIE-ONCE:B", "c": "C", "e": "E"}
    assert list(lost) == ["die-always:d"] and "2 times" in lost["die-always:d"]
    assert sorted(retried) == ["die-always:d", "die-once:b"]


def test_build_dataset_on_ray_matches_the_local_build(cluster, tiny_dataset, tmp_path):
    """configs/data/tiny.yaml built on Ray: the local build's shards byte for byte, its hash; a rerun resumes."""
    out = tmp_path / "ds"
    cmd = [sys.executable, str(REPO / "scripts" / "build_dataset.py"), "--config", str(TINY), "--out", str(out),
           "--no-progress", "--ray", cluster, *HERMETIC_POSES]
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    local = json.loads((tiny_dataset / "manifest.json").read_text())
    assert summary["failed"] == 0 and summary["characters"] == local["total"]["characters"] == 6
    shards = sorted(p.relative_to(out) for p in out.glob("*/*.npz"))
    assert shards == sorted(p.relative_to(tiny_dataset) for p in tiny_dataset.glob("*/*.npz"))
    for rel in shards:
        assert (out / rel).read_bytes() == (tiny_dataset / rel).read_bytes(), rel
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["content_hash"] == local["content_hash"] == summary["content_hash"]
    assert manifest["splits"] == local["splits"] and manifest["failed"] == {}
    stamps = {rel: (out / rel).stat().st_mtime_ns for rel in shards}
    (out / shards[0]).unlink()  # one shard lost: the rerun builds it alone
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / shards[0]).read_bytes() == (tiny_dataset / shards[0]).read_bytes()
    assert all((out / rel).stat().st_mtime_ns == stamps[rel] for rel in shards[1:])
    assert json.loads(r.stdout.strip().splitlines()[-1])["content_hash"] == local["content_hash"]


# ----------------------------------------------------------------------------------
# Without a cluster
# ----------------------------------------------------------------------------------


def test_ray_options_are_checked_before_anything_runs(tmp_path, capsys, monkeypatch):
    """Misused --ray options, and --ray without the extra: one line, exit code, no output folder."""
    from autorig.cli import main

    a = tmp_path / "a.obj"
    a.write_text("v 0 0 0\n")
    out = tmp_path / "out"
    for extra in (["--ray-transfer"], ["--ray", "--jobs", "2"], ["--ray", "--ray-workers", "0"],
                  ["--ray-cpus-per-worker", "2"]):
        assert main(["rig", str(a), str(a), "-o", str(out), *extra]) == 2, extra
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "--" in err, (extra, err)
    assert main(["rig", "--ray", str(a), str(a), "-o", str(out)]) == 2  # the address swallowed an input
    assert "--ray=ADDRESS" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails: the extra is not installed
    assert main(["rig", str(a), str(a), "-o", str(out), "--ray"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and '.[ray]' in err
    assert not out.exists()


def test_build_dataset_ray_options_are_checked_by_the_same_rules(tmp_path):
    """build_dataset.py shares autorig rig's --ray options and rules (autorig.ray_pool): misuse is one
    usage line, exit 2, before anything is planned or written."""
    out = tmp_path / "built"
    script = [sys.executable, str(REPO / "scripts" / "build_dataset.py"), "--config",
              str(REPO / "configs" / "data" / "cpu.yaml"), "--out", str(out), "--no-progress"]
    for extra, says in ((["--ray-workers", "2"], "--ray-workers only goes with --ray"),
                        (["--workers", "2", "--ray"], "--workers and --ray do not go together"),
                        (["--ray", "--ray-workers", "0"], "at least 1"),
                        (["--ray", "poses.per_character=2"], "--ray=ADDRESS")):
        r = subprocess.run(script + extra, capture_output=True, text=True)
        assert r.returncode == 2, (extra, r.stderr)
        assert says in r.stderr.strip().splitlines()[-1], (extra, r.stderr)
    assert not out.exists()


def test_transfer_sends_the_companions_an_input_names(tmp_path):
    """--ray-transfer's payload: the OBJ, its MTL and texture; the glTF, its .bin and images; nothing else."""
    from _look_fixtures import textured_parts, write_obj_mtl, write_textured_gltf

    from autorig.commands.rig_ray import CompanionIndex

    parts, materials, images, _ = textured_parts(n=600)
    write_obj_mtl(tmp_path / "dressed.obj", parts, materials, images)
    sub = tmp_path / "gl"
    sub.mkdir()
    write_textured_gltf(sub / "hero.gltf", parts, materials, images, binary=False, external_images=True)
    (tmp_path / "unrelated.png").write_bytes(b"x")
    (sub / "unrelated.png").write_bytes(b"x")
    idx = CompanionIndex()
    obj = idx.payload(str(tmp_path / "dressed.obj"))
    assert sorted(obj) == ["dressed.mtl", "dressed.obj", "shirt.png"]
    assert obj["shirt.png"] == (tmp_path / "shirt.png").read_bytes()
    gltf = idx.payload(str(sub / "hero.gltf"))
    doc = json.loads((sub / "hero.gltf").read_text())
    named = {b["uri"] for b in doc["buffers"]} | {i["uri"] for i in doc.get("images", []) if "uri" in i}
    assert sorted(gltf) == sorted({"hero.gltf"} | named) and "unrelated.png" not in gltf
    assert idx.payload(str(tmp_path / "missing.obj")) == {}


def test_large_batch_rewrites_the_summary_less_often(tmp_path, monkeypatch):
    """run_batch with a runner (as --ray passes): every row lands in summary.csv, but when a rewrite
    is slow (as at tens of thousands of rows) it is not repeated after every input."""
    from autorig.commands import rig_batch

    calls = []
    real = rig_batch.write_summary

    def slow_write(path, rows):
        calls.append(len(rows))
        time.sleep(0.02)
        real(path, rows)

    monkeypatch.setattr(rig_batch, "write_summary", slow_write)
    inputs = [str(tmp_path / f"m{i:03d}.obj") for i in range(300)]

    def runner(todo, options, record, note):
        for t in todo:  # results arriving faster than a rewrite
            record(rig_batch.Row(t.input, t.output, "ok", vertices=10, seconds=0.001))

    rows, summary = rig_batch.run_batch(inputs, tmp_path / "out", {}, progress=False, runner=runner)
    assert [r.status for r in rows] == ["ok"] * 300
    got = rig_batch.read_summary(summary)
    assert [Path(r["input"]).name for r in got] == [Path(i).name for i in inputs]
    assert calls[-1] == 300 and 2 <= len(calls) < 30, len(calls)
