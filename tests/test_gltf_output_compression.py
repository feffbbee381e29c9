"""``autorig rig --compress draco|meshopt``: a web-ready rigged.glb.

The meshopt encoder (:mod:`autorig.io.meshopt_encode`) is checked against the decoder
(itself checked against meshoptimizer in test_gltf_compression.py) on data that takes
every group mode and triangle code, and a compressed rig against meshoptimizer's own
decoding (gltf-transform, skipped without node). A hermetic textured character is rigged
plain and compressed both ways: each compressed file passes glTF-Validator and reads back,
through autorig's reader, as the plain rig (vertices within 1e-3 of the height, equal joints,
skin weights and clips). three.js's decoding is in test_viewer.py.
"""
from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _node_tools import gltf_transform, run_gltf_transform

from autorig.io.gltf_doc import GltfDocument
from autorig.io.meshopt_decode import decode_index_buffer, decode_vertex_buffer
from autorig.io.meshopt_encode import encode_index_buffer, encode_vertex_buffer

HERE = Path(__file__).resolve().parent


# ------------------------------------------------------------------ the encoder


@pytest.mark.parametrize("count,stride", [(1, 4), (15, 4), (16, 8), (17, 12), (255, 16), (256, 12), (257, 64),
                                          (1000, 4), (700, 256)])
def test_vertex_codec_round_trips(count, stride):
    rng = np.random.default_rng(count * 7 + stride)
    # Runs of equal elements (mode 0), small steps (2- and 4-bit groups with outliers) and noise (raw).
    data = rng.integers(0, 256, (count, stride)).astype(np.uint8)
    q = count // 3
    data[:q] = data[0]
    data[q: 2 * q] = np.cumsum(rng.integers(-2, 3, (q, stride)), axis=0).astype(np.uint8)
    data[2 * q: 2 * q + q // 2] += rng.integers(0, 12, (q // 2, stride)).astype(np.uint8)
    enc = encode_vertex_buffer(data)
    assert decode_vertex_buffer(enc, count, stride) == data.tobytes()
    if count >= 256:
        assert len(enc) < data.nbytes  # the runs and steps compress


def test_vertex_codec_stores_float_attributes_exactly():
    rng = np.random.default_rng(3)
    v = np.cumsum(rng.normal(0, 0.01, (5000, 3)), axis=0).astype(np.float32)
    raw = v.view(np.uint8).reshape(len(v), 12)
    back = np.frombuffer(decode_vertex_buffer(encode_vertex_buffer(raw), len(v), 12), np.float32).reshape(-1, 3)
    assert np.array_equal(back, v)


def _canonical(tris: np.ndarray) -> np.ndarray:
    """(F, 3) triangles rotated to start at their smallest index (winding kept)."""
    t = tris.reshape(-1, 3)
    r = t.argmin(axis=1)
    return np.stack([t[np.arange(len(t)), (r + k) % 3] for k in range(3)], axis=1)


def _grid_faces(n: int) -> np.ndarray:
    """(2 (n-1)^2, 3) triangles of an n x n vertex grid, the two of each quad in turn, row by row,
    vertices renumbered in the order they are first used (as --compress meshopt does)."""
    from autorig.io.gltf_compress import _first_use_order

    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).reshape(-1)
    f = np.stack([np.stack([a, a + 1, a + n], 1), np.stack([a + 1, a + n + 1, a + n], 1)], 1).reshape(-1, 3)
    order = _first_use_order(f.reshape(-1), n * n)
    new = np.empty(n * n, np.int64)
    new[order] = np.arange(n * n)
    return new[f]


@pytest.mark.parametrize("case", ["grid", "shuffled", "random", "large", "u16"])
def test_triangle_codec_round_trips(case):
    rng = np.random.default_rng(5)
    faces = _grid_faces(40)
    if case == "shuffled":
        faces = rng.permutation(faces)
    elif case == "random":
        faces = rng.integers(0, 500, (600, 3))
    elif case == "large":
        faces = np.concatenate([faces, rng.integers(0, 2**31, (50, 3)), faces[::-1] + 7])
    idx = faces.reshape(-1)
    enc = encode_index_buffer(idx)
    stride = 2 if case == "u16" else 4
    dec = decode_index_buffer(enc, len(idx), stride)
    assert np.array_equal(_canonical(dec), _canonical(faces))
    if case == "grid":
        assert len(enc) < 1.25 * len(faces)  # most triangles share an edge with the one before: one byte


# ------------------------------------------------------------------ a compressed rig


@pytest.fixture(scope="module")
def rigs(tmp_path_factory):
    """The hermetic textured character rigged plain and with each --compress method."""
    from _look_fixtures import textured_parts, write_textured_gltf

    from autorig.commands.rig_folder import rig_to_folder
    from autorig.pipeline import Pipeline

    d = tmp_path_factory.mktemp("compress")
    parts, mats, images, _ = textured_parts(2500)
    src = write_textured_gltf(d / "textured.glb", parts, mats, images)
    pipe = Pipeline(weights=None, threads=1)
    out = {}
    for method in (None, "draco", "meshopt"):
        folder = d / str(method)
        _, _, report = rig_to_folder(src, folder, formats=["glb", "json"], pipeline=pipe, compress=method)
        out[method] = (folder / "rigged.glb", report)
    return out


def _json(path: Path) -> dict:
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20: 20 + n])


def test_default_is_uncompressed_and_the_report_says_which(rigs):
    plain, rep = rigs[None]
    assert rep["compress"] is None and not _json(plain).get("extensionsUsed")
    for method, ext in (("draco", "KHR_draco_mesh_compression"), ("meshopt", "EXT_meshopt_compression")):
        path, rep = rigs[method]
        assert rep["compress"] == method
        j = _json(path)
        assert j["extensionsRequired"] == [ext]
        assert path.stat().st_size < 0.75 * plain.stat().st_size


def _validator_report(path: Path) -> dict:
    from test_io_gltf import _validator_node_path

    node_path = _validator_node_path()
    if node_path is None:
        pytest.skip("node/npm or the gltf-validator package is not available")
    proc = subprocess.run(["node", str(HERE / "gltf_validate.js"), str(path)], capture_output=True, text=True,
                          env=dict(os.environ, NODE_PATH=node_path), timeout=120)
    if proc.returncode == 2:
        pytest.skip(f"the validator could not run: {proc.stderr.strip()[:200]}")
    return json.loads(proc.stdout)


@pytest.mark.parametrize("method", ["draco", "meshopt"])
def test_compressed_rig_passes_the_khronos_validator(rigs, method):
    plain = _validator_report(rigs[None][0])
    rep = _validator_report(rigs[method][0])
    assert rep["numErrors"] == 0, rep["messages"][:10]
    warn = sorted(m["code"] for m in rep["messages"] if m["severity"] <= 1)
    assert warn == sorted(m["code"] for m in plain["messages"] if m["severity"] <= 1)  # none of its own


@pytest.mark.parametrize("method", ["draco", "meshopt"])
def test_compressed_rig_reads_back_as_the_plain_rig(rigs, method):
    from scipy.spatial import cKDTree

    from autorig.io.character import load_rigged
    from autorig.io.scene_mesh import read_gltf_scene

    a, b = load_rigged(rigs[None][0]), load_rigged(rigs[method][0])
    h = a.height()
    assert b.joint_names == a.joint_names and np.array_equal(b.parents, a.parents)
    assert np.array_equal(b.bind_matrices, a.bind_matrices)
    assert abs(b.height() - h) <= 1e-3 * h
    assert len(b.faces) == len(a.faces)
    # Vertices are renumbered (and by Draco possibly split): each decoded vertex has an
    # original within 1e-3 of the height carrying exactly its joints and weights.
    near = cKDTree(a.rest_verts).query_ball_point(b.rest_verts, 1e-3 * h)
    for k, cand in enumerate(near):
        assert cand, f"decoded vertex {k} is farther than 1e-3 of the height from every original"
        assert np.abs(a.weights[cand] - b.weights[k]).max(axis=1).min() == 0.0
    back = cKDTree(b.rest_verts).query(a.rest_verts)[0]
    assert back.max() <= 1e-3 * h  # and no original vertex is lost
    if method == "meshopt":  # lossless: the same rows in another order
        ra = np.hstack([a.rest_verts, a.weights])
        rb = np.hstack([b.rest_verts, b.weights])
        assert np.array_equal(ra[np.lexsort(ra.T)], rb[np.lexsort(rb.T)])
    for ca, cb in zip(a.clips, b.clips, strict=True):
        assert ca.name == cb.name and np.array_equal(ca.joint_pos, cb.joint_pos)
    # the mesh reader (autorig rig, autorig info) sees the same surface and look
    va, fa, la = read_gltf_scene(rigs[None][0])
    vb, fb, lb = read_gltf_scene(rigs[method][0])
    assert len(fb) == len(fa) and cKDTree(va).query(vb)[0].max() <= 1e-3 * h
    assert [sorted(p.uvs) for p in lb.primitives] == [sorted(p.uvs) for p in la.primitives]
    assert [p.material for p in lb.primitives] == [p.material for p in la.primitives]


@pytest.mark.parametrize("method", ["draco", "meshopt"])
def test_compressed_rig_decodes_as_the_reference_decoders_do(rigs, tmp_path, method):
    """gltf-transform's copy decodes the file with meshoptimizer's own decoder (or Draco's
    JavaScript one): its plain buffers equal what autorig reads from the compressed file."""
    from test_gltf_compression import assert_same_accessors

    exe = gltf_transform()
    if exe is None:
        pytest.skip("node/npm or @gltf-transform/cli is not available")
    packed = rigs[method][0]
    decoded = tmp_path / "decoded.glb"
    run_gltf_transform(exe, "copy", str(packed), str(decoded))
    assert not _json(decoded).get("extensionsRequired")
    assert_same_accessors(GltfDocument(packed), GltfDocument(decoded))


def test_compress_in_a_batch_and_a_bad_method(tmp_path):
    """The batch (several inputs) takes --compress too; an unknown method is a usage error."""
    from test_io_gltf import make_character

    from autorig.io.gltf import write_rigged_glb

    v, f, w, bnd = make_character(rings=6)
    for name in ("a", "b"):
        write_rigged_glb(tmp_path / f"{name}.glb", v, f, w, bnd)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "autorig", "rig", str(tmp_path / "a.glb"), str(tmp_path / "b.glb"),
           "--format", "glb,json", "--threads", "1"]
    bad = subprocess.run(cmd + ["-o", str(tmp_path / "x"), "--compress", "zip"], capture_output=True, text=True,
                         env=env, timeout=120)
    assert bad.returncode == 2 and "--compress" in bad.stderr and not (tmp_path / "x").exists()
    no_glb = subprocess.run([*cmd[:5], "--format", "obj", "-o", str(tmp_path / "x"), "--compress", "draco"],
                            capture_output=True, text=True, env=env, timeout=120)
    assert no_glb.returncode == 2 and len(no_glb.stderr.strip().splitlines()) == 1 and "glb" in no_glb.stderr
    assert not (tmp_path / "x").exists()
    proc = subprocess.run(cmd + ["-o", str(tmp_path / "out"), "--compress", "meshopt"], capture_output=True,
                          text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    for name in ("a", "b"):
        assert _json(tmp_path / "out" / name / "rigged.glb")["extensionsRequired"] == ["EXT_meshopt_compression"]
        assert json.loads((tmp_path / "out" / name / "report.json").read_text())["compress"] == "meshopt"
    shutil.rmtree(tmp_path / "out")
