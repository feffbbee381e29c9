"""rigged.glb and rigged.fbx as a real client sees them: Blender's own importers.

Skipped without bpy (the ``fbx`` extra). Each file is imported into an empty Blender
scene; the armature must have the 22 Mixamo bones, the meshes the input's UV layers
and materials (as Blender imports the input itself), and at the ``input_pose`` frame
the armature-deformed mesh must lie on the input mesh within 1% of its height (Blender
is Z up; :func:`autorig.io.fbx_export.inspect_in_blender` turns its points back to
Y up). A clip added by ``autorig animate`` must play: the mesh moves between frames.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from _look_fixtures import textured_parts, write_textured_gltf

from autorig.io.fbx_export import bpy_available

pytestmark = pytest.mark.skipif(not bpy_available(), reason="bpy (the fbx extra) is not installed")


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


@pytest.fixture(scope="module")
def rigged(tmp_path_factory):
    from autorig.commands.rig_folder import rig_to_folder
    from autorig.pipeline import Pipeline

    d = tmp_path_factory.mktemp("blender")
    parts, mats, images, _ = textured_parts(1500)
    src = write_textured_gltf(d / "c.glb", parts, mats, images)
    result, _, _ = rig_to_folder(src, d / "out", formats=["glb", "fbx"], pipeline=Pipeline(weights=None, threads=1))
    return src, d / "out", result


def _counts(info: dict) -> tuple[list[int], int]:
    """(sorted UV layer counts per mesh object, number of materials used by the meshes)."""
    uv = sorted(len(m["uv_layers"]) for m in info["meshes"])
    mats = {n for m in info["meshes"] for n in m["materials"]}
    return uv, len(mats)


@pytest.mark.parametrize("name", ["rigged.glb", "rigged.fbx"])
def test_blender_imports_the_rig_with_its_look_and_input_pose(rigged, name):
    from autorig.io.fbx_export import inspect_in_blender
    from autorig.skeleton import mixamo_names

    src, out, result = rigged
    given = inspect_in_blender(src)
    info = inspect_in_blender(out / name, frames=[0.0], action="input_pose")
    assert sorted(info["bones"]) == sorted(mixamo_names()) and len(info["bones"]) == 22
    assert all(m["armature_modifier"] for m in info["meshes"])
    uv_in, mats_in = _counts(given)
    uv_out, mats_out = _counts(info)
    assert uv_out == uv_in and mats_out == mats_in
    assert sum(m["vertices"] for m in info["meshes"]) == sum(m["vertices"] for m in given["meshes"])
    packed = sorted(i["packed_bytes"] for i in info["images"] if i["packed_bytes"])
    assert len(set(packed)) == len({i["packed_bytes"] for i in given["images"] if i["packed_bytes"]})
    deformed = np.asarray(info["deformed"][0])
    h = float(np.ptp(result.input_verts[:, 1]))
    err = hausdorff(deformed, result.input_verts)
    assert err < 0.01 * h, f"{name} in Blender at input_pose: {err / h:.4f} of the height off"


def test_a_clip_added_by_animate_plays_in_blender(rigged, tmp_path):
    from autorig.commands.animate import animate
    from autorig.io.bvh import write_bvh_22
    from autorig.io.fbx_export import inspect_in_blender
    from autorig.geometry.rotations import axis_angle_to_matrix
    from autorig.skeleton import JOINT_INDEX

    _, out, result = rigged
    T = 24
    local = np.tile(np.eye(3), (T, 22, 1, 1))
    t = np.linspace(0, 2 * np.pi, T)
    for name, axis, amp in (("LeftUpLeg", (1, 0, 0), 0.6), ("RightUpLeg", (1, 0, 0), -0.6),
                            ("LeftArm", (0, 0, 1), -1.0), ("RightArm", (0, 0, 1), 1.0)):
        aa = np.outer(np.sin(t) * amp, axis)
        local[:, JOINT_INDEX[name]] = np.asarray(axis_angle_to_matrix(aa))
    root = np.repeat(result.bind_joints[None, JOINT_INDEX["Hips"]], T, 0) + np.outer(t / 10, (0, 0, 1))
    bvh = tmp_path / "swing.bvh"
    write_bvh_22(bvh, result.bind_joints, local, root, fps=24.0)
    walk = tmp_path / "walk.glb"
    animate(out / "rigged.glb", bvh, walk, clip_name="swing")
    info = inspect_in_blender(walk, frames=[0.0, 6.0], action="swing")
    assert len(info["bones"]) == 22
    assert _counts(info) == _counts(inspect_in_blender(out / "rigged.glb"))  # the look came along
    act = next(a for a in info["actions"] if a["name"] == "swing")
    assert act["frame_range"][1] - act["frame_range"][0] == pytest.approx((T - 1) * 24.0 / 24.0, abs=1.0)
    a, b = (np.asarray(x) for x in info["deformed"])
    h = float(np.ptp(result.unposed_verts[:, 1]))
    assert np.linalg.norm(a - b, axis=1).max() > 0.05 * h  # the clip moves the mesh
    assert 0.6 * h < np.ptp(b[:, 1]) < 1.4 * h  # and keeps it a character of its size


def _check_centimetre_outputs(out, result) -> None:
    """A centimetre input's rigged.glb (metres) and rigged.fbx (centimetres, saying so) both
    stand at the input's height in metres in Blender, on the input as Blender places it."""
    from autorig.io.fbx import evaluate_fbx_posed, read_fbx_scene
    from autorig.io.fbx_export import inspect_in_blender

    metres = result.input_verts * 0.01
    h = float(np.ptp(metres[:, 1]))
    for name in ("rigged.glb", "rigged.fbx"):
        info = inspect_in_blender(out / name, frames=[0.0], action="input_pose")
        deformed = np.asarray(info["deformed"][0])
        assert np.ptp(deformed[:, 1]) == pytest.approx(h, rel=0.01), name
        assert hausdorff(deformed, metres) < 0.01 * h, name
    # The FBX itself, read by ufbx (not Blender): centimetre coordinates, UnitScaleFactor 1.
    d = read_fbx_scene(out / "rigged.fbx", anim=False)
    assert float(d["unit_meters"]) == pytest.approx(0.01)
    posed = evaluate_fbx_posed(out / "rigged.fbx", [(0, 0.0)])[0]
    pts = np.concatenate([posed[f"inst{k}"] for k in range(int(d["num_instances"]))])
    assert hausdorff(pts, result.input_verts) < 0.01 * float(np.ptp(result.input_verts[:, 1]))


def test_centimetre_input_gives_a_centimetre_fbx_and_a_metre_glb(tmp_path):
    """Hermetic: a humanoid in centimetres (a mesh stating 0.01 m per unit, as a Mixamo FBX
    does), rigged by the oracle models."""
    import copy

    from _rig_helpers import OracleModels, humanoid

    from autorig.commands.rig_folder import rig_to_folder
    from autorig.io.mesh import Mesh
    from autorig.pipeline import Pipeline

    c = humanoid("walk", n=3000)
    cm = copy.copy(c)
    cm.verts, cm.joints = c.verts * 100.0, c.joints * 100.0
    mesh = Mesh(cm.verts, cm.faces, up_axis="Y", source="cm.fbx", unit_meters=0.01)
    result, _, report = rig_to_folder(mesh, tmp_path / "out", formats=["glb", "fbx", "json"], up_axis="Y",
                                      pipeline=Pipeline(weights=OracleModels(cm)))
    assert np.ptp(result.input_verts[:, 1]) > 100  # the rig itself is in centimetres
    assert report["source_unit_meters"] == 0.01 and report["gltf_scale"] == 0.01
    _check_centimetre_outputs(tmp_path / "out", result)


def test_centimetre_fbx_rig_is_metres_tall_in_blender(tmp_path, shared_data):
    """AnimatedWoman.fbx states centimetres (UnitScaleFactor 1): its rigged.glb and rigged.fbx,
    imported by Blender, stand in metres; the FBX stays in centimetres."""
    from autorig.commands.rig import rig_to_folder
    from autorig.pipeline import Pipeline

    src = shared_data / "characters" / "mixamo_named" / "AnimatedWoman.fbx"
    result, _, report = rig_to_folder(src, tmp_path / "out", formats=["glb", "fbx", "json"],
                                      pipeline=Pipeline(weights=None, threads=1))
    assert report["source_unit_meters"] == pytest.approx(0.01) and report["gltf_scale"] == pytest.approx(0.01)
    _check_centimetre_outputs(tmp_path / "out", result)
