"""``autorig rig --format fbx``: Blender's FBX exporter behind the optional ``fbx`` extra.

Without bpy the format fails at once with one line naming the extra and writes nothing
(checked in a child whose ``bpy`` is hidden, so it runs with or without the extra).
With bpy (skipped otherwise) the FBX is read back through ufbx, independently of
Blender: 22 Mixamo-named bones, the skin, the ``input_pose`` take, the textures bit
for bit, the materials and each primitive's UVs, and the skin puts the T-pose back
on the input.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _look_fixtures import textured_parts, write_textured_gltf

REPO = Path(__file__).resolve().parents[1]


def _cli_without_bpy(*args: str) -> subprocess.CompletedProcess:
    code = ("import sys; sys.modules['bpy'] = None\n"  # import bpy now fails, as without the extra
            "from autorig.cli import main\nsys.exit(main(sys.argv[1:]))")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=300)


def test_fbx_without_the_extra_fails_at_once_and_writes_nothing(tmp_path):
    parts, mats, images, _ = textured_parts(800)
    src = write_textured_gltf(tmp_path / "c.glb", parts, mats, images)
    out = tmp_path / "out"
    p = _cli_without_bpy("rig", str(src), "-o", str(out), "--format", "glb,fbx")
    assert p.returncode == 1
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and '".[fbx]"' in lines[0] and "Traceback" not in p.stderr
    assert not out.exists() and not [x for x in tmp_path.iterdir() if x.name.startswith(".out")]
    # It is checked before the input is even read.
    p = _cli_without_bpy("rig", str(tmp_path / "missing.glb"), "-o", str(out), "--format", "fbx")
    assert p.returncode == 1 and '".[fbx]"' in p.stderr


def test_fbx_is_listed_but_not_a_default_format():
    from autorig.commands.rig import parse_formats
    from autorig.commands.rig_folder import DEFAULT_FORMATS, FORMATS

    assert "fbx" in FORMATS and "fbx" not in DEFAULT_FORMATS
    assert parse_formats("glb,fbx") == ["glb", "fbx"]


# ----------------------------------------------------------------------------- with bpy

bpy_required = pytest.mark.skipif(
    not __import__("autorig.io.fbx_export", fromlist=["bpy_available"]).bpy_available(),
    reason="bpy (the fbx extra) is not installed")


@pytest.fixture(scope="module")
def rigged_fbx(tmp_path_factory):
    from autorig.commands.rig_folder import rig_to_folder
    from autorig.pipeline import Pipeline

    d = tmp_path_factory.mktemp("fbx")
    parts, mats, images, _ = textured_parts(1500)
    src = write_textured_gltf(d / "c.glb", parts, mats, images)
    result, written, report = rig_to_folder(src, d / "out", formats=["glb", "fbx", "json"],
                                            pipeline=Pipeline(weights=None, threads=1))
    return src, d / "out", result, written, report


@bpy_required
def test_fbx_has_the_mixamo_rig_the_take_and_the_look(rigged_fbx):
    from scipy.spatial import cKDTree

    from autorig.io.fbx import evaluate_fbx_posed, read_fbx_scene
    from autorig.io.mesh import load_mesh
    from autorig.skeleton import mixamo_names

    src, out, result, written, report = rigged_fbx
    fbx = out / "rigged.fbx"
    assert "rigged.fbx" in written and fbx.stat().st_size > 0
    assert report["export_timings_s"]["rigged.fbx"] > 0
    d = read_fbx_scene(fbx, anim=False)
    assert float(d["unit_meters"]) == 1.0  # a glTF input (metres) gives an FBX in metres
    bones = [str(n) for n, b in zip(d["node_names"], d["node_is_bone"]) if b]
    assert sorted(bones) == sorted(mixamo_names())
    assert [str(s) for s in d["stack_names"]] == ["input_pose"]
    skinned = [k for k in range(int(d["num_instances"])) if f"inst{k}_cl_bone" in d]
    assert len(skinned) == int(d["num_instances"]) == 2  # both input meshes, each with a skin

    look_in, look_out = load_mesh(src).look, load_mesh(fbx).look
    assert sorted(im.data for im in look_out.images) == sorted(im.data for im in look_in.images)
    assert sorted(m.name for m in look_out.materials) == sorted(m.name for m in look_in.materials)
    assert len(look_out.primitives) == len(look_in.primitives)
    by_name = {look_out.materials[p.material].name: p for p in look_out.primitives}
    for p in look_in.primitives:
        q = by_name[look_in.materials[p.material].name]
        assert q.num_vertices == p.num_vertices
        for s, uv in p.uvs.items():
            t = cKDTree(q.uvs[s])
            assert t.query(uv)[0].max() < 1e-5

    # The skin at the take's first frame puts the T-pose back on the input (in file units).
    posed = evaluate_fbx_posed(fbx, [(0, 0.0)])[0]
    pts = np.concatenate([posed[f"inst{k}"] for k in range(int(d["num_instances"]))])
    pts = pts * float(d["unit_meters"])  # the glTF input is in metres
    h = float(np.ptp(result.input_verts[:, 1]))
    err = max(cKDTree(result.input_verts).query(pts)[0].max(), cKDTree(pts).query(result.input_verts)[0].max())
    assert err < 0.01 * h, f"input_pose in the FBX is {err / h:.4f} heights off"


def test_a_failing_fbx_writer_leaves_no_output(tmp_path, monkeypatch):
    """Whatever goes wrong in Blender becomes one InputError, and the atomic output folder
    is not created (the GLB written before it is not left behind either)."""
    import autorig.io.fbx_export as fe
    from autorig.commands.rig_folder import rig_to_folder
    from autorig.errors import InputError
    from autorig.pipeline import Pipeline

    def broken(task, timeout=0, **args):
        raise InputError("Blender glb_to_fbx failed: RuntimeError: simulated")

    monkeypatch.setattr(fe, "bpy_available", lambda: True)
    monkeypatch.setattr(fe, "run_blender", broken)
    parts, mats, images, _ = textured_parts(800)
    src = write_textured_gltf(tmp_path / "c.glb", parts, mats, images)
    with pytest.raises(InputError, match="simulated"):
        rig_to_folder(src, tmp_path / "out", formats=["glb", "fbx"], pipeline=Pipeline(weights=None, threads=1))
    assert not (tmp_path / "out").exists()
    assert [x.name for x in tmp_path.iterdir()] == ["c.glb"]


@bpy_required
def test_blender_child_errors_are_one_line(tmp_path):
    from autorig.errors import InputError
    from autorig.io.fbx_export import inspect_in_blender

    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(InputError) as e:
        inspect_in_blender(bad)
    assert str(e.value).startswith("Blender inspect failed") and "\n" not in str(e.value)
