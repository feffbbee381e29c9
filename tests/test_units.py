"""glTF outputs are in metres: a centimetre input's rig is scaled in its data.

glTF's unit is the metre (spec 3.4, "Coordinate System and Units"). ``autorig rig``
multiplies the positions it writes to rigged.glb (vertices, joints, root motion) by the
input's metres-per-unit; the other outputs stay in file units, and report.json says
which scale was applied.
"""
from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from _rig_helpers import OracleModels, humanoid


def _centimetre_character():
    c = humanoid("walk", n=3000)
    cm = copy.copy(c)
    cm.verts = c.verts * 100.0
    cm.joints = c.joints * 100.0
    return c, cm


def test_centimetre_input_gives_a_rig_in_metres(tmp_path):
    from autorig.commands.rig import rig_to_folder
    from autorig.io.character import load_rigged
    from autorig.io.mesh import Mesh
    from autorig.pipeline import Pipeline

    c, cm = _centimetre_character()
    mesh = Mesh(cm.verts, cm.faces, up_axis="Y", source="cm.fbx", unit_meters=0.01)
    out = tmp_path / "rig"
    result, _, report = rig_to_folder(mesh, out, formats=["glb", "obj", "json"], up_axis="Y",
                                      pipeline=Pipeline(weights=OracleModels(cm)))
    height_cm = result.height
    assert height_cm > 100  # the pipeline works in file units
    rig = load_rigged(out / "rigged.glb")
    assert rig.height() == pytest.approx(height_cm / 100.0, rel=1e-6)
    np.testing.assert_allclose(rig.bind_positions[rig.joint_names.index("mixamorig:Hips")],
                               result.bind_joints[0] / 100.0, atol=1e-6)
    # the input-pose clip's root moves in metres too
    np.testing.assert_allclose(rig.clips[0].joint_pos[0, rig.joint_names.index("mixamorig:Hips")],
                               result.posed_joints[0] / 100.0, atol=1e-5)
    # the OBJ keeps file units
    v = np.array([line.split()[1:4] for line in (out / "unposed.obj").read_text().splitlines()
                  if line.startswith("v ")], dtype=float)
    assert np.ptp(v[:, 1]) == pytest.approx(height_cm, rel=1e-6)
    rep = json.loads((out / "report.json").read_text())
    assert rep["source_unit_meters"] == 0.01 and rep["gltf_scale"] == 0.01
    assert rep["bind_height"] == pytest.approx(height_cm)


def test_unitless_input_is_taken_as_metres(tmp_path):
    from autorig.commands.rig import rig_to_folder
    from autorig.io.character import load_rigged
    from autorig.pipeline import Pipeline

    c = humanoid("walk", n=3000)
    out = tmp_path / "rig"
    result, _, report = rig_to_folder((c.verts, c.faces), out, formats=["glb", "json"], up_axis="Y",
                                      pipeline=Pipeline(weights=OracleModels(c)))
    assert report["source_unit_meters"] is None and report["gltf_scale"] == 1.0
    assert load_rigged(out / "rigged.glb").height() == pytest.approx(result.height, rel=1e-6)


def test_info_states_the_unit(tmp_path):
    from test_io_gltf import make_character

    from autorig.io.gltf import write_rigged_glb

    v, f, w, b = make_character()
    p = tmp_path / "c.glb"
    write_rigged_glb(p, v, f, w, b)
    proc = subprocess.run([sys.executable, "-m", "autorig", "info", str(p)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "unit: metre (1 m per unit); glTF outputs scaled by 1 to metres" in proc.stdout
    obj = tmp_path / "c.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a+1} {b_+1} {c+1}\n" for a, b_, c in f))
    proc = subprocess.run([sys.executable, "-m", "autorig", "info", str(obj)], capture_output=True, text=True,
                          timeout=300)
    assert "unit: not stated by the format (taken as metres)" in proc.stdout


def test_centimetre_fbx_states_its_unit(shared_data):
    from autorig.commands.info import describe

    d = describe(shared_data / "characters" / "mixamo_named" / "AnimatedWoman.fbx")
    assert d["unit_meters"] == pytest.approx(0.01) and d["gltf_scale"] == pytest.approx(0.01)
