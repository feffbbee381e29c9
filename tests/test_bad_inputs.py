"""A corpus of bad and odd inputs for ``autorig rig``, generated here.

Every case runs the real CLI in a subprocess and must end with either its one-line
error and documented exit code, or success (possibly with warnings): never a
traceback, and never a partial output folder or a leftover temporary folder.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from _rig_helpers import REPO, humanoid, pair_into_quads, tiny_weights, write_obj


@dataclass
class Case:
    name: str
    file: str
    code: int  # expected exit status
    warn: str | None = None  # substring expected in a warning (success cases)
    args: tuple = ()


def _sphere(center, r, n=2):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=n, radius=r)
    return np.asarray(s.vertices) + np.asarray(center), np.asarray(s.faces)


def _merge(*parts):
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def build_corpus(d: Path) -> list[Case]:
    import pygltflib
    import trimesh

    c = humanoid("walk", n=3000)
    v, f = c.verts, c.faces
    cases: list[Case] = []

    (d / "empty.obj").write_bytes(b"")
    cases.append(Case("empty file", "empty.obj", 3))
    (d / "random.glb").write_bytes(np.random.default_rng(0).bytes(4096))
    cases.append(Case("random bytes", "random.glb", 3))
    (d / "random.obj").write_bytes(np.random.default_rng(1).bytes(4096))
    cases.append(Case("random bytes as OBJ", "random.obj", 3))
    trimesh.Trimesh(v, f, process=False).export(d / "full.glb")
    blob = (d / "full.glb").read_bytes()
    (d / "truncated.glb").write_bytes(blob[: len(blob) * 6 // 10])
    cases.append(Case("truncated GLB", "truncated.glb", 3))
    (d / "notes.xyz").write_text("1 2 3\n")
    cases.append(Case("unsupported extension", "notes.xyz", 3))
    cases.append(Case("missing file", "does_not_exist.obj", 3))

    gl = pygltflib.GLTF2(scenes=[pygltflib.Scene(nodes=[0])], nodes=[pygltflib.Node(name="empty")], scene=0)
    gl.save_binary(str(d / "nomesh.glb"))
    cases.append(Case("GLB with no mesh", "nomesh.glb", 4))

    write_obj(d / "collinear.obj", np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]]),
              np.array([[0, 1, 2], [1, 2, 3]]))
    cases.append(Case("degenerate all-collinear", "collinear.obj", 5))
    vn = v.copy()
    vn[17] = np.nan
    write_obj(d / "nan.obj", vn, f)
    cases.append(Case("NaN coordinates", "nan.obj", 6))
    write_obj(d / "points.obj", v)
    cases.append(Case("no faces (OBJ)", "points.obj", 7))
    trimesh.PointCloud(v).export(d / "points.ply")
    cases.append(Case("point cloud (PLY)", "points.ply", 7))
    write_obj(d / "triangle.obj", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    cases.append(Case("single triangle", "triangle.obj", 8))
    g = np.stack(np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 20), indexing="ij"), -1).reshape(-1, 2)
    plane_v = np.c_[g[:, 0], np.zeros(len(g)), g[:, 1]]
    i = np.arange(19)[:, None] * 20 + np.arange(19)[None, :]
    i = i.reshape(-1)
    plane_f = np.concatenate([np.c_[i, i + 1, i + 20], np.c_[i + 1, i + 21, i + 20]])
    write_obj(d / "plane.obj", plane_v, plane_f)
    cases.append(Case("flat plane (too thin)", "plane.obj", 8))

    # ---- odd but valid inputs: they must rig (exit 0), some with a warning
    quads, tris = pair_into_quads(f)
    write_obj(d / "quads.obj", v, tris, quads=quads)
    cases.append(Case("quads", "quads.obj", 0))
    ms = _merge((v, f), _sphere(c.joints[5] + [0.03, 0.09, 0.08], 0.015), _sphere(c.joints[5] + [-0.03, 0.09, 0.08], 0.015),
                _sphere(c.joints[5] + [0.0, 0.3, 0.0], 0.06))
    write_obj(d / "multishell.obj", *ms)
    cases.append(Case("multi-shell", "multishell.obj", 0, warn="shells"))
    Rz = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Y-up -> Z-up (inverse of up_axis_rotation("Z"))
    write_obj(d / "zup.obj", v @ Rz.T, f)
    cases.append(Case("Z-up (guessed)", "zup.obj", 0))
    cases.append(Case("Z-up (--up-axis Z)", "zup.obj", 0, args=("--up-axis", "Z")))
    write_obj(d / "yup.obj", v, f)
    cases.append(Case("Y-up", "yup.obj", 0))
    write_obj(d / "small.obj", v * 0.01, f)
    cases.append(Case("scale 0.01", "small.obj", 0))
    write_obj(d / "big.obj", v * 100.0, f)
    cases.append(Case("scale 100", "big.obj", 0))
    fin = np.array([[0.0, 0.0, 0.15]]) + v[f[0, 0]]
    e0 = f[0, :2]
    nm_v = np.concatenate([v, fin])
    nm_f = np.concatenate([f, [[e0[0], e0[1], len(v)]]])
    write_obj(d / "nonmanifold.obj", nm_v, nm_f)
    cases.append(Case("non-manifold edge", "nonmanifold.obj", 0, warn="non-manifold"))
    keep = np.ones(len(f), bool)
    keep[np.random.default_rng(2).choice(len(f), 40, replace=False)] = False
    write_obj(d / "holes.obj", v, f[keep])
    cases.append(Case("holes", "holes.obj", 0, warn="open"))
    trimesh.Trimesh(v, f, process=False).export(d / "binary.stl")
    cases.append(Case("binary STL (split vertices)", "binary.stl", 0))
    c5 = humanoid("walk", n=5500)
    big = trimesh.Trimesh(c5.verts, c5.faces, process=False)
    while len(big.vertices) < 300_000:
        big = big.subdivide()
    big.export(d / "big300k.ply")
    cases.append(Case(f"{len(big.vertices) // 1000}K vertices", "big300k.ply", 0, args=("--format", "glb,json")))
    return cases


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    d = tmp_path_factory.mktemp("corpus")
    return d, build_corpus(d)


@pytest.fixture(scope="module")
def weights():
    return tiny_weights()


def _run_cli(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "autorig", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env=env)


def test_corpus_is_large_enough(corpus):
    _, cases = corpus
    assert len(cases) >= 15
    assert len({c.code for c in cases}) >= 6  # every error class and success are exercised


def _check_case(i: int, case: Case, d: Path, weights: Path) -> list[str]:
    out = d / f"out_{i}"
    args = ["rig", str(d / case.file), "-o", str(out), "--weights", str(weights), "--no-preview", "--threads", "1",
            *case.args]
    p = _run_cli(args, d)
    leftovers = [x.name for x in d.iterdir() if x.name.startswith(f".out_{i}.")]
    problems = []
    if "Traceback" in p.stderr or "Traceback" in p.stdout:
        problems.append("traceback:\n" + p.stderr[-2000:])
    if p.returncode != case.code:
        problems.append(f"exit {p.returncode}, expected {case.code}; stderr: {p.stderr.strip()[-500:]}")
    if leftovers:
        problems.append(f"temporary folders left: {leftovers}")
    if case.code != 0:
        lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
        if len(lines) != 1 or not lines[0].startswith("autorig: error: "):
            problems.append(f"expected one error line, got {lines!r}")
        if out.exists():
            problems.append("an output folder was created for a failed run")
    else:
        missing = [w for w in ("report.json", "rigged.glb") if not (out / w).is_file()]
        if missing:
            problems.append(f"missing outputs {missing}")
        if case.warn and case.warn not in p.stderr:
            problems.append(f"expected a warning mentioning {case.warn!r}; stderr: {p.stderr.strip()[-500:]}")
        rep = json.loads((out / "report.json").read_text()) if (out / "report.json").is_file() else {}
        if rep and sorted(rep.get("warnings", [])) != sorted(
                ln[len("autorig: warning: "):] for ln in p.stderr.splitlines() if ln.startswith("autorig: warning: ")):
            problems.append("report.json warnings differ from the printed ones")
    return [f"[{case.name}] " + " | ".join(problems)] if problems else []


def test_every_input_fails_cleanly_or_rigs(corpus, weights):
    from concurrent.futures import ThreadPoolExecutor

    d, cases = corpus
    # Two CLI processes at a time (each on one torch thread): the cases are independent.
    with ThreadPoolExecutor(max_workers=2) as ex:
        results = list(ex.map(lambda ic: _check_case(ic[0], ic[1], d, weights), enumerate(cases)))
    failures = [f for r in results for f in r]
    assert not failures, "\n".join(failures)


def test_failed_run_keeps_previous_output(corpus, weights, tmp_path):
    """A failing rerun into an existing output folder leaves the earlier result intact."""
    d, _ = corpus
    out = tmp_path / "out"
    ok = _run_cli(["rig", str(d / "yup.obj"), "-o", str(out), "--weights", str(weights), "--format", "json"], d)
    assert ok.returncode == 0, ok.stderr
    before = (out / "report.json").read_bytes()
    bad = _run_cli(["rig", str(d / "nan.obj"), "-o", str(out), "--weights", str(weights)], d)
    assert bad.returncode == 6
    assert (out / "report.json").read_bytes() == before
    assert sorted(x.name for x in out.iterdir() if x.name[0] != ".") == ["report.json"]


def test_usage_errors_exit_2(corpus, weights):
    d, _ = corpus
    p = _run_cli(["rig", str(d / "yup.obj"), "-o", str(d / "u"), "--format", "glb,usd"], d)
    assert p.returncode == 2 and "Traceback" not in p.stderr and not (d / "u").exists()
    p = _run_cli(["rig", str(d / "yup.obj")], d)  # -o missing
    assert p.returncode == 2 and "Traceback" not in p.stderr
