"""autorig.io.obj_fast reads what trimesh reads: property tests against trimesh itself.

Random meshes are written as OBJ in every layout exporters use (positions only, with
UVs, with normals, both; triangles or quads; positive or negative indices; UVs with a
third coordinate; comments, ``o``/``g``/``s`` lines, CRLF line ends; with or without a
material and its MTL). Where the fast reader accepts a file, its vertices, faces, UVs
and material name must equal ``trimesh.load(path, process=False)``'s exactly, and the
loaders built on it (:func:`autorig.io.mesh.load_mesh`) must give the same mesh and look
as the trimesh path. Files it must leave to trimesh return None.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

trimesh = pytest.importorskip("trimesh")

from autorig.io import obj_fast  # noqa: E402
from autorig.io.obj_fast import DEFAULT_MATERIAL, read_obj_fast  # noqa: E402


def _fmt(x: float) -> str:
    return repr(float(x))


@st.composite
def obj_files(draw):
    """(OBJ text, MTL text or None, what the fast reader is expected to do: True = read it)."""
    nv = draw(st.integers(3, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    v = rng.normal(size=(nv, 3)) * draw(st.sampled_from([1e-3, 1.0, 250.0]))
    quads = draw(st.booleans())
    nf = draw(st.integers(1, 40))
    faces = rng.integers(0, nv, size=(nf, 4 if quads else 3))
    layout = draw(st.sampled_from(["v", "v/t", "v//n", "v/t/n"]))
    has_t = "t" in layout
    has_n = "n" in layout
    nt = draw(st.integers(1, 12)) if has_t else 0
    nn = draw(st.integers(1, 12)) if has_n else 0
    tex = rng.integers(0, nt, size=faces.shape) if has_t else None
    nor = rng.integers(0, nn, size=faces.shape) if has_n else None
    negative = draw(st.booleans())
    uv3 = draw(st.booleans())
    material = draw(st.sampled_from([None, "Skin", "Body Mat"]))
    write_mtl = draw(st.booleans())
    extra_mtls = draw(st.integers(0, 2))
    crlf = draw(st.booleans())
    comments = draw(st.booleans())

    def ref(i, n, count):
        # OBJ indices: 1-based, or negative counted back from the last one written so far
        return str(i - count) if negative else str(i + 1)

    lines = ["# written by a property test"] if comments else []
    if material is not None or write_mtl:
        lines.append("mtllib test.mtl")
    lines.append("o Body")
    lines += [f"v {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in v]
    if has_t:
        uv = rng.random(size=(nt, 3 if uv3 else 2))
        lines += ["vt " + " ".join(_fmt(x) for x in row) for row in uv]
    if has_n:
        vn = rng.normal(size=(nn, 3))
        lines += ["vn " + " ".join(_fmt(x) for x in row) for row in vn]
    if comments:
        lines.append("# faces")
    lines.append("g body")
    if material is not None:
        lines.append(f"usemtl {material}")
    lines.append("s 1")
    for k in range(nf):
        corners = []
        for c in range(faces.shape[1]):
            s = ref(faces[k, c], None, nv)
            if layout == "v/t":
                s += "/" + ref(tex[k, c], None, nt)
            elif layout == "v//n":
                s += "//" + ref(nor[k, c], None, nn)
            elif layout == "v/t/n":
                s += "/" + ref(tex[k, c], None, nt) + "/" + ref(nor[k, c], None, nn)
            corners.append(s)
        lines.append("f " + " ".join(corners))
    text = ("\r\n" if crlf else "\n").join(lines) + "\n"
    mtl = None
    if write_mtl:
        names = ([material] if material else []) + [f"Other{i}" for i in range(extra_mtls)]
        mtl = "".join(f"newmtl {n}\nKd 0.8 0.6 0.5\nNs 20\nillum 2\n" for n in names) or "# empty\n"
    return text, mtl


def _write(tmp_path, text, mtl):
    p = tmp_path / "mesh.obj"
    p.write_bytes(text.encode())
    m = tmp_path / "test.mtl"
    if mtl is not None:
        m.write_text(mtl)
    elif m.exists():
        m.unlink()
    return p


def _trimesh_reference(path):
    loaded = trimesh.load(str(path), process=False)
    assert isinstance(loaded, trimesh.Trimesh)
    uv = getattr(loaded.visual, "uv", None)
    mat = getattr(getattr(loaded.visual, "material", None), "name", None)
    return np.asarray(loaded.vertices), np.asarray(loaded.faces), uv, mat


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obj_files())
def test_fast_reader_equals_trimesh(tmp_path, case):
    text, mtl = case
    path = _write(tmp_path, text, mtl)
    got = read_obj_fast(path)
    # Every file this strategy writes is of the kinds the fast path exists for.
    assert got is not None, text[:300]
    v, f, uv, mat = _trimesh_reference(path)
    assert got.verts.dtype == np.float64 and got.faces.dtype == np.int64
    assert np.array_equal(got.verts, v)
    assert np.array_equal(got.faces, f)
    if uv is None or len(uv) != len(v):
        assert got.uv is None
    else:
        assert got.uv is not None and np.array_equal(got.uv, uv)
    assert got.material == mat


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obj_files())
def test_load_mesh_same_with_and_without_fast_path(tmp_path, monkeypatch_session, case):
    """The loaders built on the reader give the same mesh and look as with trimesh."""
    from autorig.io.mesh import load_mesh

    text, mtl = case
    path = _write(tmp_path, text, mtl)
    try:
        fast = load_mesh(path)
    except Exception as e:  # noqa: BLE001 - the error must be the same one
        fast = e
    with monkeypatch_session.context() as mp:
        mp.setattr(obj_fast, "read_obj_fast", lambda *a, **k: None)
        try:
            slow = load_mesh(path)
        except Exception as e:  # noqa: BLE001
            slow = e
    if isinstance(slow, Exception):
        assert type(fast) is type(slow) and str(fast) == str(slow)
        return
    assert np.array_equal(fast.verts, slow.verts) and np.array_equal(fast.faces, slow.faces)
    assert fast.up_axis == slow.up_axis
    assert (fast.look is None) == (slow.look is None)
    if fast.look is not None:
        assert len(fast.look.primitives) == len(slow.look.primitives)
        for a, b in zip(fast.look.primitives, slow.look.primitives):
            assert np.array_equal(a.verts_index, b.verts_index) and np.array_equal(a.faces, b.faces)
            assert a.material == b.material and a.mesh_name == b.mesh_name
            assert a.uvs.keys() == b.uvs.keys()
            for k in a.uvs:
                assert np.array_equal(a.uvs[k], b.uvs[k])


@pytest.fixture(scope="module")
def monkeypatch_session():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


@pytest.mark.parametrize("text", [
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3 4 1\n",             # an n-gon
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 3 4\n",       # triangles and quads mixed
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\nf 1 2 3\n",             # layouts mixed
    "v 0 0 0 1 0 0\nv 1 0 0 1 0 0\nv 0 1 0 1 0 0\nf 1 2 3\n",          # vertex colours
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\nusemtl b\nf 3 2 1\n",  # two materials
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nusemtl a\nf 3 2 1\n",         # faces before the material
    "v 0 0 0\nv 1 0 \\\n0\nv 0 1 0\nf 1 2 3\n",                        # a line continuation
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nf 1 2 3\n",                     # a line element
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",                            # an index out of range
    "v 0 0 0\nv 1 0 0\nv 0 1 x\nf 1 2 3\n",                            # a word for a number
    "v 0 0 0\nv 1 0 0\nv 0 1 0\n",                                     # no faces
    "v 0 0 0\n\tv 1 0 0\nv 0 1 0\nf 1 2 3\n",                          # a tab
])
def test_unusual_files_are_left_to_trimesh(tmp_path, text):
    p = tmp_path / "odd.obj"
    p.write_text(text)
    assert read_obj_fast(p) is None


def test_latin1_file_is_left_to_trimesh(tmp_path):
    p = tmp_path / "latin.obj"
    p.write_bytes("# caf\xe9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".encode("latin-1"))
    assert read_obj_fast(p) is None


def test_unresolved_material_with_uvs_gets_trimesh_default_name(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n"
                 "usemtl Skin\nf 1/1 2/2 3/3\n")
    got = read_obj_fast(p)
    assert got is not None and got.material == DEFAULT_MATERIAL
    assert got.material == _trimesh_reference(p)[3]


def test_rig_of_obj_does_not_import_trimesh(tmp_path):
    """The point of the reader: loading an exporter OBJ leaves trimesh unimported."""
    import subprocess
    import sys

    p = tmp_path / "m.obj"
    p.write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\n"
                 "usemtl Skin\nf 1/1 2/2 3/3\nf 1/1 3/3 4/2\nf 1/1 4/2 2/2\nf 2/2 4/2 3/3\n")
    (tmp_path / "m.mtl").write_text("newmtl Skin\nKd 0.8 0.7 0.6\n")
    code = ("import sys; from autorig.io.mesh import load_mesh; m = load_mesh(sys.argv[1]); "
            "print(len(m.verts), 'trimesh' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["4", "False"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obj_files(), st.sampled_from(["a.mtl", "my mat.mtl", ""]))
def test_mtllib_names_as_obj_materials_reads_them(tmp_path, case, extra_lib):
    """The fast reader hands obj_materials the same library names it would read from the text."""
    text, mtl = case
    if "mtllib" not in text:
        return
    text = text.replace("mtllib test.mtl", "mtllib test.mtl\nmtllib " + extra_lib if extra_lib else "mtllib test.mtl")
    path = _write(tmp_path, text, mtl)
    got = read_obj_fast(path)
    assert got is not None
    names = [ln.split(None, 1)[1].strip() if len(ln.split(None, 1)) > 1 else ""
             for ln in path.read_text(errors="replace").splitlines() if ln.startswith("mtllib")]
    assert got.mtllibs == names
