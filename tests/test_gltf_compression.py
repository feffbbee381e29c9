"""Compressed and quantized glTF input: EXT_meshopt_compression, KHR_mesh_quantization,
and files that require extensions nobody decodes.

The bitstream tests check the decoder against the specification's own worked example
and against small reference encoders written here from the same specification; the
gltf-transform tests check it against meshoptimizer's encoder and decoder (bundled in
the npm CLI), on a hermetic character compressed in the test.
"""
from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest
from _node_tools import gltf_transform, run_gltf_transform

from autorig.io.gltf_doc import GltfDocument, UnsupportedExtensionError, _dequantize
from autorig.io.meshopt_decode import (
    MeshoptError,
    decode_buffer_view,
    decode_index_buffer,
    decode_index_sequence,
    decode_vertex_buffer,
    filter_exponential,
    filter_octahedral,
    filter_quaternion,
)

# ------------------------------------------------------------------ reference encoders


def _zigzag8(d: np.ndarray) -> np.ndarray:
    d = d.astype(np.int16)
    return (((d << 1) ^ (d >> 7)) & 0xFF).astype(np.uint8)


def encode_vertices(data: np.ndarray, rng: np.random.Generator) -> bytes:
    """(count, stride) uint8 -> an ATTRIBUTES stream, each group in a random mode that
    can hold it (so all four modes and the sentinels are exercised)."""
    count, stride = data.shape
    out = bytearray([0xA0])
    max_block = min((8192 // stride) & ~15, 256)
    baseline = rng.integers(0, 256, stride).astype(np.uint8)
    prev = baseline
    done = 0
    while done < count:
        n = min(count - done, max_block)
        block = data[done: done + n]
        deltas = (block.astype(np.int16) - np.vstack([prev[None], block[:-1]]).astype(np.int16)) & 0xFF
        z = _zigzag8(deltas.astype(np.uint8).view(np.int8))
        groups = (n + 15) // 16
        for col in range(stride):
            zc = np.zeros(groups * 16, np.uint8)
            zc[:n] = z[:, col]
            header = bytearray((groups + 3) // 4)
            body = bytearray()
            for g in range(groups):
                v = zc[16 * g: 16 * g + 16]
                ok = [m for m, fits in ((0, not v.any()), (1, True), (2, True), (3, True)) if fits]
                m = int(rng.choice(ok))
                header[g >> 2] |= m << ((g & 3) * 2)
                if m == 3:
                    body += bytes(v)
                elif m in (1, 2):
                    bits = 2 if m == 1 else 4
                    cap = (1 << bits) - 1
                    codes = np.minimum(v, cap)
                    per = 8 // bits
                    for k in range(0, 16, per):
                        b = 0
                        for q in range(per):
                            b |= int(codes[k + q]) << (8 - bits - bits * q)
                        body.append(b)
                    body += bytes(v[v >= cap])
            out += header + body
        prev = block[-1]
        done += n
    out += bytes(max(0, 32 - stride)) + bytes(baseline)
    return bytes(out)


def _leb(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def encode_triangles(idx: np.ndarray) -> bytes:
    """(F, 3) triangles -> a TRIANGLES stream that uses three of its codes: a fresh
    triangle (0xf0 with codeaux 0x00), an edge-FIFO hit with an explicit third index
    (0xXf), and three explicit indices (0xff with 0xff)."""
    codes, data = bytearray(), bytearray()
    edges: list[tuple[int, int]] = []  # most recent last
    verts: list[int] = []
    nxt = last = 0

    def explicit(v):
        nonlocal last
        d = (v - last)
        last = v
        data.extend(_leb(((d << 1) ^ (d >> 31)) & 0xFFFFFFFF))

    for a, b, c in idx.tolist():
        hit = next((x for x in range(min(15, len(edges))) if edges[-1 - x] == (a, b)), None)
        if (a, b, c) == (nxt, nxt + 1, nxt + 2):
            codes.append(0xF0)
            nxt += 3
            edges += [(b, a), (c, b), (a, c)]
            verts += [a, b, c]
        elif hit is not None and c != nxt:
            codes.append((hit << 4) | 0x0F)
            explicit(c)
            edges += [(c, b), (a, c)]
            verts.append(c)
        else:
            codes.append(0xFF)
            data.append(0xFF)
            for v in (a, b, c):
                explicit(v)
            edges += [(b, a), (c, b), (a, c)]
            verts += [a, b, c]
    return bytes([0xE1]) + bytes(codes) + bytes(data) + bytes(16)


# ------------------------------------------------------------------ bitstream


def test_vertex_codec_decodes_the_specification_example():
    # Appendix A: a 4-bit sentinel group and the deltas it stands for.
    group = bytes([0x17, 0x5F, 0xF0, 0xBC, 0x77, 0xA9, 0x21, 0x00, 0x34, 0xB5])
    want = np.array([-1, -4, -3, 26, -91, 0, -6, 6, -4, -4, 5, -5, 1, -1, 0, 0])
    stream = bytes([0xA0, 0b10]) + group + bytes([0]) * 3 + bytes(32)  # 4 columns, baseline 0
    out = np.frombuffer(decode_vertex_buffer(stream, 16, 4), np.uint8).reshape(16, 4)
    assert np.array_equal(out[:, 0], np.cumsum(want) % 256)
    assert not out[:, 1:].any()


@pytest.mark.parametrize("count,stride", [(1, 4), (16, 4), (37, 12), (300, 64), (1000, 8), (5, 256)])
def test_vertex_codec_round_trips_every_group_mode(count, stride):
    rng = np.random.default_rng(count * 1000 + stride)
    # Smooth columns (small deltas: the 2- and 4-bit modes) beside random ones.
    smooth = np.cumsum(rng.integers(-2, 3, (count, stride)), axis=0)
    data = np.where(rng.random(stride) < 0.5, smooth, rng.integers(0, 256, (count, stride))) & 0xFF
    data = data.astype(np.uint8)
    stream = encode_vertices(data, rng)
    assert decode_vertex_buffer(stream, count, stride) == data.tobytes()
    with pytest.raises(MeshoptError):
        decode_vertex_buffer(stream[:-40], count, stride)  # truncated
    with pytest.raises(MeshoptError):
        decode_vertex_buffer(bytes([0xA1]) + stream[1:], count, stride)  # another codec version


def test_triangle_codec_round_trips():
    rng = np.random.default_rng(3)
    tri = [(0, 1, 2), (2, 1, 3), (3, 1, 70000), (5, 9, 4), (6, 7, 8), (8, 7, 2), (70000, 0, 11)]
    tri += [tuple(t) for t in rng.integers(0, 500, (40, 3))]
    idx = np.array(tri)
    out = decode_index_buffer(encode_triangles(idx), idx.size, 4)
    assert np.array_equal(out, idx.reshape(-1))
    with pytest.raises(MeshoptError):  # 70000 does not fit 2-byte indices
        decode_index_buffer(encode_triangles(idx), idx.size, 2)


def test_index_codec_round_trips_with_both_baselines():
    idx = [5, 6, 100, 7, 101, 8, 0, 8 + 2**30 - 1, 3]  # deltas span [-2^30, 2^30 - 1]
    last, data = [0, 0], bytearray()
    for k, v in enumerate(idx):
        base = k % 2
        d = v - last[base]
        last[base] = v
        data += _leb((((d << 1) ^ (d >> 31)) & 0x7FFFFFFF) << 1 | base)
    out = decode_index_sequence(bytes([0xD1]) + bytes(data) + bytes(4), len(idx), 4)
    assert out.tolist() == idx


def test_filters_decode_unit_vectors_quaternions_and_floats():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(200, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for dt, K in ((np.int8, 8), (np.int16, 12)):
        one = (1 << (K - 1)) - 1
        p = v / np.abs(v).sum(axis=1, keepdims=True)  # octahedral projection
        neg = p[:, 2] < 0
        px = np.where(neg, (1 - np.abs(p[:, 1])) * np.sign(p[:, 0]), p[:, 0])
        py = np.where(neg, (1 - np.abs(p[:, 0])) * np.sign(p[:, 1]), p[:, 1])
        enc = np.stack([np.round(px * one), np.round(py * one), np.full(len(v), one), np.arange(len(v)) % 7],
                       axis=1).astype(dt)
        out = filter_octahedral(enc)
        got = out[:, :3] / np.iinfo(dt).max
        assert np.abs(got - v).max() < 4.0 / one
        assert np.array_equal(out[:, 3], enc[:, 3])  # the fourth component passes through
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    big = np.abs(q).argmax(axis=1)
    q[q[np.arange(200), big] < 0] *= -1
    K, one = 14, (1 << 13) - 1
    rest = np.stack([q[np.arange(200), (big + 1 + k) % 4] for k in range(3)], axis=1)
    enc = np.concatenate([np.round(rest * np.sqrt(2) * one), ((one & ~3) | big)[:, None]], axis=1).astype(np.int16)
    got = filter_quaternion(enc) / 32767.0
    assert np.abs(got - q).max() < 2e-3
    m = rng.integers(-(1 << 23), 1 << 23, 50)
    e = rng.integers(-30, 30, 50)
    codes = ((e.astype(np.int64) << 24) | (m & 0xFFFFFF)).astype(np.uint32).view(np.int32)
    assert np.array_equal(filter_exponential(codes), np.ldexp(m.astype(np.float64), e).astype(np.float32))


def test_buffer_view_rejects_bad_modes_and_strides():
    with pytest.raises(MeshoptError, match="filter"):
        decode_buffer_view({"mode": "TRIANGLES", "filter": "OCTAHEDRAL", "count": 3, "byteStride": 2}, b"")
    with pytest.raises(MeshoptError, match="byteStride"):
        decode_buffer_view({"mode": "ATTRIBUTES", "filter": "QUATERNION", "count": 1, "byteStride": 4},
                           bytes([0xA0]) + bytes(40))
    with pytest.raises(MeshoptError, match="mode"):
        decode_buffer_view({"mode": "BLOCKS", "count": 1, "byteStride": 4}, b"")


def test_normalized_integers_dequantize_by_the_accessor_rules():
    assert _dequantize(np.array([-128, -127, 0, 127], np.int8)).tolist() == [-1.0, -1.0, 0.0, 1.0]
    assert _dequantize(np.array([0, 255], np.uint8)).tolist() == [0.0, 1.0]
    assert _dequantize(np.array([-32768, 32767], np.int16)).tolist() == [-1.0, 1.0]
    assert _dequantize(np.array([65535], np.uint16)).tolist() == [1.0]


# ------------------------------------------------------------------ whole files


def _glb(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    return (struct.pack("<4sII", b"glTF", 2, 28 + len(js) + len(blob)) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(blob), b"BIN\0") + blob)


def _triangle_doc(required: list[str]) -> bytes:
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    doc = {"asset": {"version": "2.0"}, "extensionsUsed": required, "extensionsRequired": required,
           "buffers": [{"byteLength": len(pos)}], "bufferViews": [{"buffer": 0, "byteLength": len(pos)}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                          "min": [0, 0, 0], "max": [1, 1, 0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}],
           "scenes": [{"nodes": [0]}]}
    return _glb(doc, pos)


def test_required_extension_nobody_decodes_is_one_error_naming_it(tmp_path):
    p = tmp_path / "future.glb"
    p.write_bytes(_triangle_doc(["KHR_mesh_quantization", "EXT_frobnicate_geometry"]))
    with pytest.raises(UnsupportedExtensionError, match="EXT_frobnicate_geometry"):
        GltfDocument(p)
    out = tmp_path / "out"
    for cmd in (["info", str(p)], ["rig", str(p), "-o", str(out)]):
        proc = subprocess.run([sys.executable, "-m", "autorig", *cmd], capture_output=True, text=True, timeout=300)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 3 if cmd[0] == "rig" else proc.returncode != 0, proc.stderr
        assert len(lines) == 1 and "EXT_frobnicate_geometry" in lines[0], proc.stderr
        assert "degenerate" not in lines[0] and "KHR_mesh_quantization" not in lines[0]
    assert not out.exists()
    # Extensions it does decode, required or not, read as usual.
    q = tmp_path / "fine.glb"
    q.write_bytes(_triangle_doc(["KHR_mesh_quantization", "EXT_meshopt_compression"]))
    assert GltfDocument(q).accessor(0).shape == (3, 3)


def _semantic_accessors(d: GltfDocument) -> dict:
    """Accessors by what they are (mesh/primitive/attribute, skin), not by index: a
    rewriter may renumber them."""
    out = {}
    for mi, m in enumerate(d.j["meshes"]):
        for pi, p in enumerate(m["primitives"]):
            for k, v in p["attributes"].items():
                out[(mi, pi, k)] = v
            if "indices" in p:
                out[(mi, pi, "indices")] = p["indices"]
            for ti, t in enumerate(p.get("targets", [])):
                for k, v in t.items():
                    out[(mi, pi, f"target{ti}", k)] = v
    for si, s in enumerate(d.j.get("skins", [])):
        if "inverseBindMatrices" in s:
            out[("skin", si)] = s["inverseBindMatrices"]
    for ai, a in enumerate(d.j.get("animations", [])):
        for si, s in enumerate(a["samplers"]):
            out[("anim", ai, si, "in")] = s["input"]
            out[("anim", ai, si, "out")] = s["output"]
    return out


def assert_same_accessors(a: GltfDocument, b: GltfDocument):
    ra, rb = _semantic_accessors(a), _semantic_accessors(b)
    assert ra.keys() == rb.keys()
    for k in ra:
        x, y = a.accessor_raw(ra[k]), b.accessor_raw(rb[k])
        assert x.dtype == y.dtype and np.array_equal(x, y), k


def _pack_and_decode(exe: str, plain, folder, command: str, *options: str):
    """``plain`` compressed by ``gltf-transform COMMAND`` into ``folder``, and gltf-transform's own decoding
    of that file back to plain buffers (``copy``): (packed, decoded) paths."""
    packed, decoded = folder / f"{command}.glb", folder / "decoded.glb"
    run_gltf_transform(exe, command, str(plain), str(packed), *options)
    run_gltf_transform(exe, "copy", str(packed), str(decoded))
    return packed, decoded


@pytest.fixture(scope="module")
def meshopt_character(tmp_path_factory):
    """A hermetic rigged character, its GLB, and the same file quantized and meshopt-
    compressed by gltf-transform (meshoptimizer's encoder), plus gltf-transform's own
    decoding of that file back to plain buffers."""
    exe = gltf_transform()
    if exe is None:
        pytest.skip("node/npm or @gltf-transform/cli is not available")
    from test_io_gltf import make_animation, make_character

    from autorig.io.gltf import write_rigged_glb

    d = tmp_path_factory.mktemp("meshopt")
    verts, faces, weights, bind = make_character(rings=6)
    plain = d / "plain.glb"
    write_rigged_glb(plain, verts, faces, weights, bind, [make_animation("wave", 12, 30.0, 1)])
    return (plain, *_pack_and_decode(exe, plain, d, "meshopt", "--level", "high"))


def test_meshopt_file_decodes_exactly_as_meshoptimizer_does(meshopt_character):
    _, packed, decoded = meshopt_character
    a = GltfDocument(packed)
    assert {"EXT_meshopt_compression", "KHR_mesh_quantization"} <= set(a.j.get("extensionsRequired", []))
    modes = {v["extensions"]["EXT_meshopt_compression"]["mode"] for v in a.j["bufferViews"]
             if "EXT_meshopt_compression" in v.get("extensions", {})}
    assert {"ATTRIBUTES", "TRIANGLES"} <= modes
    assert_same_accessors(a, GltfDocument(decoded))


def test_meshopt_character_rigs_like_the_uncompressed_one(meshopt_character):
    _compare_rigs(*meshopt_character[:2], bits=14)


def _compare_rigs(plain, packed, bits: int):
    """The compressed file's rig equals the plain one's within the quantization step."""
    from autorig.io.character import load_rigged
    from autorig.io.scene_mesh import read_gltf_scene

    a, b = load_rigged(plain), load_rigged(packed)
    assert a.joint_names == b.joint_names
    assert np.array_equal(a.parents, b.parents)
    h = a.height()
    # bits-bit positions: one step is 1/(2^bits - 1) of the largest extent.
    step = np.ptp(a.rest_verts, axis=0).max() / (2**bits - 1)
    # The vertex order may change (the encoder reorders for locality): match by position.
    from scipy.spatial import cKDTree

    # Tubes meet at the joints, so a position may have several vertices with different
    # weights: each decoded vertex must have an original one near it with its weights.
    near = cKDTree(a.rest_verts).query_ball_point(b.rest_verts, 2 * step)
    for k, cand in enumerate(near):
        assert cand, f"vertex {k} is farther than the quantization step from every original"
        assert np.abs(a.weights[cand] - b.weights[k]).max(axis=1).min() <= 1.0 / 255 + 1e-6  # 8-bit weights
    assert abs(b.height() - h) <= 2 * step
    assert np.abs(b.bind_positions - a.bind_positions).max() <= 1e-5 * h
    assert len(b.faces) == len(a.faces)
    va, fa, _ = read_gltf_scene(plain)
    vb, fb, _ = read_gltf_scene(packed)
    assert len(fb) == len(fa) and np.abs(np.sort(vb, axis=0) - np.sort(va, axis=0)).max() <= 2 * step
    clip_a, clip_b = a.clips[0], b.clips[0]
    assert clip_a.num_frames == clip_b.num_frames
    assert np.abs(clip_a.joint_pos - clip_b.joint_pos).max() <= 1e-3 * h  # 16-bit rotations


def _draco_glb(verts: np.ndarray, faces: np.ndarray, bits: int = 14) -> bytes:
    """A one-primitive GLB whose geometry is only Draco data, written by DracoPy's encoder
    (Google's Draco), with accessors that hold no buffer view, as the extension specifies."""
    import DracoPy

    blob = DracoPy.encode(verts.astype(np.float32), faces.astype(np.uint32), quantization_bits=bits,
                          preserve_order=True)
    pos_id = next(a["unique_id"] for a in DracoPy.decode(blob).attributes if a["attribute_type"] == 0)
    doc = {"asset": {"version": "2.0"}, "extensionsUsed": ["KHR_draco_mesh_compression"],
           "extensionsRequired": ["KHR_draco_mesh_compression"],
           "buffers": [{"byteLength": len(blob)}], "bufferViews": [{"buffer": 0, "byteLength": len(blob)}],
           "accessors": [{"componentType": 5125, "count": int(faces.size), "type": "SCALAR"},
                         {"componentType": 5126, "count": len(verts), "type": "VEC3",
                          "min": verts.min(0).tolist(), "max": verts.max(0).tolist()}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "extensions": {
               "KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": pos_id}}}}]}],
           "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}]}
    return _glb(doc, blob)


def test_draco_primitive_from_dracopy_reads_within_the_quantization_step(tmp_path):
    from autorig.io.mesh import load_mesh
    from test_io_gltf import make_character

    verts, faces, _, _ = make_character()
    p = tmp_path / "draco.glb"
    p.write_bytes(_draco_glb(verts, faces, bits=14))
    m = load_mesh(p)
    step = np.ptp(verts, axis=0).max() / (2**14 - 1)
    assert np.array_equal(m.faces, faces)
    assert np.abs(m.verts - verts).max() <= step
    proc = subprocess.run([sys.executable, "-m", "autorig", "info", str(p)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"vertices: {len(verts)}" in proc.stdout and f"faces: {len(faces)}" in proc.stdout


def test_corrupt_draco_data_is_unreadable_not_degenerate(tmp_path):
    from test_io_gltf import make_character

    verts, faces, _, _ = make_character()
    data = bytearray(_draco_glb(verts, faces))
    js_len = struct.unpack_from("<I", data, 12)[0]
    body = 20 + js_len + 8
    data[body + 8: body + 200] = bytes(192)  # wipe the Draco stream past its header
    p = tmp_path / "broken.glb"
    p.write_bytes(bytes(data))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "autorig", "rig", str(p), "-o", str(out)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 3, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Draco" in proc.stderr and "degenerate" not in proc.stderr
    assert not out.exists()


@pytest.fixture(scope="module")
def draco_character(meshopt_character, tmp_path_factory):
    """The same hermetic character Draco-compressed by gltf-transform (Google's encoder)."""
    exe = gltf_transform()
    plain = meshopt_character[0]
    return (plain, *_pack_and_decode(exe, plain, tmp_path_factory.mktemp("draco"), "draco"))


def test_draco_file_decodes_as_dracos_own_decoder_does(draco_character):
    _, packed, decoded = draco_character
    a = GltfDocument(packed)
    assert "KHR_draco_mesh_compression" in a.j.get("extensionsRequired", [])
    assert_same_accessors(a, GltfDocument(decoded))


def test_draco_character_rigs_like_the_uncompressed_one(draco_character):
    _compare_rigs(*draco_character[:2], bits=14)


def _split_glb(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    js = json.loads(data[20: 20 + n])
    m = struct.unpack_from("<I", data, 20 + n)[0]
    return js, data[28 + n: 28 + n + m]


def test_texture_transform_is_kept_and_ktx2_textures_dropped_with_a_warning(tmp_path):
    from _look_fixtures import textured_parts, write_textured_gltf

    from autorig.io.gltf import write_rigged_glb
    from autorig.io.scene_mesh import read_gltf_scene

    parts, materials, images, c = textured_parts()
    src = write_textured_gltf(tmp_path / "look.glb", parts, materials, images)
    doc, blob = _split_glb(src.read_bytes())
    transform = {"offset": [0.5, 0.0], "scale": [0.5, 1.0], "rotation": 0.25}
    tex_mats = [m for m in doc["materials"] if "baseColorTexture" in m.get("pbrMetallicRoughness", {})]
    tex_mats[0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"] = {"KHR_texture_transform": transform}
    # A KTX2 texture (only the KTX2 magic and a header's worth of bytes: nothing decodes it here).
    ktx = b"\xabKTX 20\xbb\r\n\x1a\n" + bytes(68)
    blob += b"\0" * (-len(blob) % 4)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(ktx)})
    blob += ktx
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["images"].append({"bufferView": len(doc["bufferViews"]) - 1, "mimeType": "image/ktx2", "name": "rough"})
    doc["textures"].append({"name": "rough_tex", "extensions": {"KHR_texture_basisu": {"source": len(doc["images"]) - 1}}})
    doc["materials"][-1]["occlusionTexture"] = {"index": len(doc["textures"]) - 1}
    doc["extensionsUsed"] = ["KHR_texture_transform", "KHR_texture_basisu"]
    doc["extensionsRequired"] = ["KHR_texture_basisu"]
    p = tmp_path / "ext.glb"
    p.write_bytes(_glb(doc, blob))
    verts, faces, look = read_gltf_scene(p)
    assert [w for w in look.warnings if "KHR_texture_basisu" in w and "rough_tex" in w]
    assert all(m.occlusion_texture is None for m in look.materials)
    kept = [m.base_color_texture for m in look.materials if m.base_color_texture is not None]
    assert any(t.extensions == {"KHR_texture_transform": transform} for t in kept)
    out = tmp_path / "rigged.glb"
    w = np.zeros((len(verts), 22))
    w[:, 0] = 1.0
    write_rigged_glb(out, verts, faces, w, c.joints, look=look)
    od, _ = _split_glb(out.read_bytes())
    assert "KHR_texture_transform" in od.get("extensionsUsed", [])
    assert "KHR_texture_basisu" not in json.dumps(od)
    assert any(m.get("pbrMetallicRoughness", {}).get("baseColorTexture", {}).get("extensions") ==
               {"KHR_texture_transform": transform} for m in od["materials"])


def test_webp_texture_reads_and_is_written_as_png(tmp_path):
    import io

    from PIL import Image as PILImage, features
    from _look_fixtures import textured_parts, write_textured_gltf

    from autorig.io.gltf import write_rigged_glb
    from autorig.io.scene_mesh import read_gltf_scene

    if not features.check("webp"):
        pytest.skip("this Pillow has no WebP codec")
    parts, materials, images, c = textured_parts()
    src = write_textured_gltf(tmp_path / "look.glb", parts, materials, images)
    doc, blob = _split_glb(src.read_bytes())
    pixels = np.asarray(PILImage.open(io.BytesIO(images[0][0])).convert("RGB"))
    buf = io.BytesIO()
    PILImage.fromarray(pixels).save(buf, format="WEBP", lossless=True)
    webp = buf.getvalue()
    blob += b"\0" * (-len(blob) % 4)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(webp)})
    blob += webp
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["images"][0] = {"bufferView": len(doc["bufferViews"]) - 1, "mimeType": "image/webp", "name": "shirt"}
    for t in doc["textures"]:
        if t.get("source") == 0:  # as gltf-transform writes it: the WebP source only in the extension
            del t["source"]
            t["extensions"] = {"EXT_texture_webp": {"source": 0}}
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["EXT_texture_webp"]
    p = tmp_path / "webp.glb"
    p.write_bytes(_glb(doc, blob))
    verts, faces, look = read_gltf_scene(p)
    assert not look.warnings
    assert look.images[0].mime == "image/webp" and look.images[0].data == webp
    assert any(m.base_color_texture is not None for m in look.materials)
    out = tmp_path / "rigged.glb"
    w = np.zeros((len(verts), 22))
    w[:, 0] = 1.0
    write_rigged_glb(out, verts, faces, w, c.joints, look=look)
    written = GltfDocument(out)
    img = written.j["images"][0]
    assert img["mimeType"] == "image/png" and "EXT_texture_webp" not in json.dumps(written.j)
    got = np.asarray(PILImage.open(io.BytesIO(written.image_bytes(img))).convert("RGB"))
    assert np.array_equal(got, pixels)


# ------------------------------------------------------------------ the VALID avatars


def test_valid_avatar_matches_meshoptimizers_decoding(shared_data, tmp_path):
    exe = gltf_transform()
    if exe is None:
        pytest.skip("node/npm or @gltf-transform/cli is not available")
    src = sorted((shared_data / "characters" / "valid_avatars").glob("*.glb"))[0]
    out = tmp_path / "decoded.glb"
    run_gltf_transform(exe, "copy", str(src), str(out))
    assert_same_accessors(GltfDocument(src), GltfDocument(out))


def test_valid_avatar_loads_as_a_training_character(shared_data):
    from autorig.data.characters import load_rigged_character
    from autorig.skeleton import JOINT_NAMES

    src = sorted((shared_data / "characters" / "valid_avatars").glob("*.glb"))[-1]
    ch = load_rigged_character(src)
    assert not ch.placed.any() and not ch.meta["missing_joints"]  # all 22 from the file
    assert ch.num_vertices > 20000 and len(ch.faces) > 50000  # welded from about 37K
    j = {n: ch.rest_joints[i] for i, n in enumerate(JOINT_NAMES)}
    assert np.isfinite(ch.rest_joints).all()
    assert j["Head"][1] > j["Neck"][1] > j["Spine2"][1] > j["Hips"][1] > j["LeftLeg"][1] > j["LeftFoot"][1]
    assert j["LeftHand"][0] * j["RightHand"][0] < 0 and abs(j["LeftHand"][1] - j["LeftArm"][1]) < 0.1  # T-pose
    np.testing.assert_allclose(ch.weights.sum(1), 1.0, atol=1e-6)
