"""Static mesh loading: every format, scene transforms, up axis, clear errors."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from autorig.errors import InputError
from autorig.io.mesh import connected_components, guess_up_axis, load_mesh


def _box(extents=(1.0, 2.0, 0.5), at=(0, 0, 0)):
    return trimesh.creation.box(extents=extents).apply_translation(at)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb", "gltf"])
def test_every_trimesh_format_roundtrips_geometry(tmp_path, ext):
    m = _box(at=(3, 4, 5))
    p = tmp_path / f"box.{ext}"
    m.export(p)
    got = load_mesh(p)
    assert got.faces.shape[1] == 3 and got.faces.dtype == np.int64 and got.verts.dtype == np.float64
    np.testing.assert_allclose(got.verts.min(0), m.bounds[0], atol=1e-6)
    np.testing.assert_allclose(got.verts.max(0), m.bounds[1], atol=1e-6)
    # Same surface: total area agrees whatever the vertex splitting.
    area = trimesh.Trimesh(got.verts, got.faces, process=False).area
    assert area == pytest.approx(m.area, rel=1e-6)
    assert got.up_axis == ("Y" if ext in ("glb", "gltf") else "unknown")
    assert got.source == str(p)


def test_quads_are_triangulated(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 3 4\nf 1 2 5\n")
    m = load_mesh(p)
    assert len(m.faces) == 3


def test_scene_node_transforms_are_applied(tmp_path):
    scene = trimesh.Scene()
    T = trimesh.transformations.translation_matrix((10, 0, 0)) @ trimesh.transformations.rotation_matrix(
        np.pi / 2, (0, 0, 1))
    scene.add_geometry(_box((1, 2, 3)), node_name="a", transform=T)
    scene.add_geometry(_box((1, 1, 1)), node_name="b", transform=trimesh.transformations.translation_matrix((0, 5, 0)))
    p = tmp_path / "scene.glb"
    scene.export(p)
    m = load_mesh(p)
    assert len(m.faces) == 24
    assert connected_components(m.verts, m.faces) == 2
    # Rotated 90 degrees about Z: the 1 x 2 box spans 2 along X around x = 10.
    a = m.verts[m.verts[:, 0] > 5]
    np.testing.assert_allclose(np.ptp(a, axis=0), [2, 1, 3], atol=1e-6)
    np.testing.assert_allclose(a.mean(0)[:1], [10], atol=1e-6)


@pytest.mark.parametrize("content, name, needle", [
    (None, "missing.obj", "no such file"),
    (b"", "empty.obj", "empty"),
    (b"solid x\nendsolid x\n", "nothing.stl", "no"),
    (b"v 0 0 0\nv 1 1 1\n", "cloud.obj", "point cloud"),
    (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n",
     "cloud.ply", "point cloud"),
    (b"v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", "nan.obj", "NaN"),
    (b"hello", "mesh.xyz", "unsupported mesh format"),
    (b"\x00\x01garbage", "bad.fbx", "cannot read FBX"),
    (b"\x00\x01garbage", "bad.glb", "cannot read"),
])
def test_unusable_files_raise_input_error(tmp_path, content, name, needle):
    p = tmp_path / name
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(InputError, match=needle):
        load_mesh(p)


def _figure(up: int, span_ratio: float = 0.95):
    """A T-pose stick figure with its height along axis ``up``."""
    parts = [_box((0.3, 0.7, 0.2), (0, 1.15, 0)), _box((0.12, 0.8, 0.12), (-0.1, 0.4, 0)),
             _box((0.12, 0.8, 0.12), (0.1, 0.4, 0)), _box((0.22, 0.22, 0.22), (0, 1.65, 0)),
             _box((1.8 * span_ratio, 0.08, 0.08), (0, 1.4, 0))]
    m = trimesh.util.concatenate(parts)
    v = m.vertices.copy()
    order = {0: [1, 0, 2], 1: [0, 1, 2], 2: [0, 2, 1]}[up]
    return v[:, order], m.faces


@pytest.mark.parametrize("up", [0, 1, 2])
def test_guess_up_axis_tells_height_from_arm_span(up):
    v, f = _figure(up)
    assert guess_up_axis(v, f) == "XYZ"[up]


def test_guess_up_axis_single_dominant_extent():
    v = np.random.default_rng(0).normal(size=(500, 3)) * [0.2, 0.3, 2.0]
    assert guess_up_axis(v) == "Z"


def test_fbx_meshes_as_posed_in_file(shared_data):
    files = sorted((shared_data / "characters").glob("*/*.fbx"))
    assert len(files) >= 17  # the folder grows; SOURCES.md lists what is there
    for f in files:
        m = load_mesh(f)
        assert m.up_axis == "Y", f.name
        assert len(m.verts) > 100 and len(m.faces) > 100
        assert np.isfinite(m.verts).all()
        assert m.faces.max() < len(m.verts)
