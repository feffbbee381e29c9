"""``autorig rig`` on many inputs: a folder of good meshes, a garbage file and an
unsupported extension, through the real CLI with two worker processes.

The rigs use the shipped weights (the default); nothing here depends on their
accuracy: the checks are on the batch's bookkeeping (one subfolder per input, the
summary, the exit code, skipping on rerun) and on each subfolder being a complete
single-rig output.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from _rig_helpers import REPO, humanoid, write_obj

HERE = Path(__file__).resolve().parent


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    return subprocess.run([sys.executable, "-m", "autorig", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=900)


def _rows(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {Path(r["input"]).name: r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    d = tmp_path_factory.mktemp("batch")
    src = d / "meshes"
    src.mkdir()
    walker, croucher = humanoid("walk", n=2500), humanoid("crouch", n=2000)
    write_obj(src / "walker.obj", walker.verts, walker.faces)
    write_obj(src / "croucher.obj", croucher.verts, croucher.faces)
    (src / "walker.mtl").write_text("newmtl skin\n")  # a companion file: not an input
    (src / "garbage.obj").write_bytes(np.random.default_rng(0).bytes(6000))
    (src / "scan.xyz").write_text("1 2 3\n")
    (src / ".hidden.obj").write_text("v 0 0 0\n")
    # One more file named on the command line, outside the folder.
    extra = write_obj(d / "single.obj", walker.verts, walker.faces)
    out = d / "out"
    p = _cli("rig", src, extra, "-o", out, "--jobs", "2", "--no-preview")
    # Kept as a test artefact (the reruns below rewrite it).
    art = Path(os.environ.get("AUTORIG_TEST_ARTEFACTS", Path(tempfile.gettempdir()) / "autorig-test-artefacts"))
    art.mkdir(parents=True, exist_ok=True)
    if (out / "summary.csv").is_file():
        shutil.copy(out / "summary.csv", art / "batch-summary.csv")
    return src, extra, out, p, {"walker.obj": len(walker.verts), "croucher.obj": len(croucher.verts),
                                "single.obj": len(walker.verts)}


def test_one_subfolder_per_input_and_a_summary(batch):
    src, extra, out, p, nverts = batch
    assert p.returncode == 1, p.stderr  # garbage.obj failed
    assert "Traceback" not in p.stderr
    assert "rigging" in p.stderr and "mesh/s" in p.stderr  # the tqdm bar
    rows = _rows(out)
    assert sorted(rows) == ["croucher.obj", "garbage.obj", "scan.xyz", "single.obj", "walker.obj"]
    for name, n in nverts.items():
        r = rows[name]
        assert r["status"] == "ok" and r["error"] == "", r
        assert int(r["vertices"]) == n and float(r["seconds"]) > 0
        sub = out / Path(name).stem
        assert r["output"] == str(sub)
        assert {"rigged.glb", "report.json", "unposed.obj", "weights.npz", ".autorig-output"} <= \
            {f.name for f in sub.iterdir()}
        assert np.load(sub / "weights.npz")["weights"].shape == (n, 22)
        sc = json.loads((sub / "report.json").read_text())["selfcheck"]
        assert r["verdict"] == sc["verdict"] and float(r["score"]) == pytest.approx(sc["score"], abs=1e-3)
    assert rows["garbage.obj"]["verdict"] == rows["scan.xyz"]["verdict"] == ""
    counts = {v: sum(r["verdict"] == v for r in rows.values()) for v in ("good", "check", "failed")}
    assert f"verdicts: {counts['good']} good, {counts['check']} check, {counts['failed']} failed" in p.stdout
    bad = rows["garbage.obj"]
    assert bad["status"] == "failed" and "garbage.obj" in bad["error"] and "\n" not in bad["error"]
    assert not (out / "garbage").exists()  # failed inputs leave no folder
    assert rows["scan.xyz"]["status"] == "unsupported" and ".xyz" in rows["scan.xyz"]["error"]
    assert sorted(f.name for f in out.iterdir()) == ["croucher", "single", "summary.csv", "walker"]
    assert f"autorig view {out}" in p.stdout
    assert "autorig: error:" in p.stderr and "garbage.obj" in p.stderr


def test_rerun_skips_finished_folders_and_overwrite_redoes_them(batch):
    src, extra, out, _, _ = batch
    glb = out / "walker" / "rigged.glb"
    before = glb.stat().st_mtime_ns
    p = _cli("rig", src, extra, "-o", out, "--no-preview")
    assert p.returncode == 1 and "Traceback" not in p.stderr
    rows = _rows(out)
    assert {rows[n]["status"] for n in ("walker.obj", "croucher.obj", "single.obj")} == {"skipped"}
    assert rows["walker.obj"]["vertices"] != ""  # rebuilt from the folder's report.json
    assert rows["walker.obj"]["verdict"] in ("good", "check", "failed")
    assert rows["garbage.obj"]["status"] == "failed"  # failures are retried
    assert glb.stat().st_mtime_ns == before
    p = _cli("rig", src / "walker.obj", src / "croucher.obj", "-o", out, "--no-preview", "--overwrite", "--strict")
    rows = _rows(out)
    # --strict: a batch with a failed verdict exits 1 (all its rigs are still written)
    assert p.returncode == (1 if any(r["verdict"] == "failed" for r in rows.values()) else 0), p.stderr
    assert sorted(rows) == ["croucher.obj", "walker.obj"] and {r["status"] for r in rows.values()} == {"ok"}
    assert glb.stat().st_mtime_ns != before


def test_single_input_keeps_its_own_folder(tmp_path):
    c = humanoid("walk", n=2500)
    src = write_obj(tmp_path / "one.obj", c.verts, c.faces)
    p = _cli("rig", src, "-o", tmp_path / "out", "--format", "glb,json")
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == [".autorig-output", "report.json", "rigged.glb"]


def test_batch_refuses_a_single_rig_folder_as_its_root(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / ".autorig-output").write_text("x")
    p = _cli("rig", tmp_path / "a.obj", tmp_path / "b.obj", "-o", tmp_path / "out")
    assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_output_names_are_unique():
    from autorig.commands.rig_batch import output_names

    names = output_names([Path("a/x.obj"), Path("b/x.ply"), Path("c/y.fbx"), Path("d/y.fbx"), Path("summary.obj")])
    assert names == ["x_obj", "x_ply", "y_fbx", "y_fbx-2", "summary"]
    assert len(set(names)) == len(names)
