"""A small numpy OBJ reader for the common case, so rigging an OBJ need not import trimesh.

``trimesh`` costs ~0.5 s to import in a fresh process, more than parsing an 8K-vertex
OBJ. :func:`read_obj_fast` reads the files game exporters write (``v``/``vt``/``vn``
lines, all-triangle or all-quad faces of one index layout, at most one material)
and returns exactly what ``trimesh.load(path, process=False)`` would give for them:
the same vertices in the same order (a position used with several UVs or normals is
split the way trimesh splits it), the same faces, the same UVs and material name.
Anything else (n-gons, mixed layouts, several materials, vertex colours, line
continuations, odd encodings, malformed numbers, out-of-range indices) returns None
and the caller reads the file with trimesh as before, so every error and every
unusual file behaves as it did. tests/test_obj_fast.py checks the equality on random
meshes against trimesh itself.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: MTL keys that trimesh's material constructor takes as named arguments: left to trimesh.
_MTL_RESERVED = frozenset(("image", "diffuse", "ambient", "specular", "glossiness", "name"))
#: Name of the material trimesh gives a textured mesh whose ``usemtl`` it could not resolve.
DEFAULT_MATERIAL = "material_0"


@dataclass
class FastOBJ:
    """One OBJ as trimesh would load it into a single mesh.

    Attributes:
        verts: (V, 3) float64, split per distinct (position, UV[, normal]) corner as trimesh does.
        faces: (F, 3) int64.
        uv: (V, 2) float64 texture coordinates as in the file (v up), or None.
        material: the material name trimesh's mesh would carry (``usemtl`` name, or
            :data:`DEFAULT_MATERIAL` for UVs without a known material), or None.
        mtllibs: the file named by each ``mtllib`` line, as
            :func:`autorig.io.look_readers.obj_materials` reads them from the text.
    """

    verts: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    material: str | None
    mtllibs: list[str] | None = None


def read_obj_fast(path: str | Path, data: bytes | None = None) -> FastOBJ | None:
    """The OBJ at ``path`` (its bytes ``data``, when already read) as trimesh loads it, or
    None where only trimesh should read it."""
    path = Path(path)
    try:
        data = path.read_bytes() if data is None else data
        data.decode("utf-8")  # trimesh guesses other encodings; leave those to it
    except (OSError, UnicodeDecodeError):
        return None
    try:
        return _parse(data, path)
    except (ValueError, IndexError, TypeError, OverflowError):
        return None  # anything unexpected: trimesh reads it (and reports it) as before


def _numbers(block: bytes, count: int, dtype) -> np.ndarray | None:
    """``count`` numbers of whitespace-separated ``block``, or None if it holds another count.

    The same ``np.fromstring`` call as trimesh's, so where the count matches the values do too."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # stops at a non-number: the count tells
        flat = np.fromstring(block, sep=" ", dtype=dtype)
    return flat if flat.size == count else None


class _Lines:
    """Where each line of an OBJ starts and ends and what kind it is, found in numpy, not a loop.

    ``data`` starts and ends with a newline and has no empty lines."""

    KINDS = {b"v ": 1, b"vt": 2, b"vn": 3, b"f ": 4, b"o ": 5, b"g ": 5, b"s ": 5, b"us": 6, b"mt": 7}

    def __init__(self, data: bytes):
        self.data = data
        raw = np.frombuffer(data, dtype=np.uint8)
        nl = np.flatnonzero(raw == 10)
        self.starts, self.ends = nl[:-1] + 1, nl[1:]
        c0 = raw[self.starts].astype(np.int32)
        c1 = raw[np.minimum(self.starts + 1, len(raw) - 1)].astype(np.int32)
        c2 = raw[np.minimum(self.starts + 2, len(raw) - 1)].astype(np.int32)
        code = c0 * 256 + c1
        kind = np.zeros(len(self.starts), dtype=np.int8)
        for k, val in self.KINDS.items():
            kind[code == k[0] * 256 + k[1]] = val
        kind[(kind == 2) | (kind == 3)] *= (c2[(kind == 2) | (kind == 3)] == 32)  # "vt " / "vn " only
        kind[c0 == ord("#")] = 8
        self.kind = kind

    def known(self) -> bool:
        if not np.all(self.kind > 0):
            return False
        for k, word in ((6, b"usemtl "), (7, b"mtllib ")):
            if not all(self.data.startswith(word, s) for s in self.starts[self.kind == k]):
                return False
        return True

    def index(self, kind: int) -> np.ndarray:
        return np.flatnonzero(self.kind == kind)

    def block(self, kind: int, skip: int) -> tuple[bytes, int]:
        """The text after the first ``skip`` bytes of every line of ``kind``, newline-separated, and their count."""
        idx = self.index(kind)
        if len(idx) == 0:
            return b"", 0
        d = self.data
        if idx[-1] - idx[0] + 1 == len(idx):
            # exporters write each kind in one run of lines: cut the run, no per-line work
            body = d[self.starts[idx[0]] + skip: self.ends[idx[-1]]]
            return body.replace(d[self.starts[idx[0]] - 1: self.starts[idx[0]] + skip], b"\n"), len(idx)
        return b"\n".join(d[s + skip: e] for s, e in zip(self.starts[idx], self.ends[idx])), len(idx)

    def text(self, i: int) -> str:
        return self.data[self.starts[i]: self.ends[i]].decode("utf-8")


def _parse(data: bytes, path: Path) -> FastOBJ | None:
    data = data.strip().replace(b"\r\n", b"\n")
    if b"\r" in data or b"\\\n" in data or b"+e" in data or b"-e" in data or b"\t" in data:
        return None  # trimesh rewrites these; leave them to it
    while b"\n\n" in data:
        data = data.replace(b"\n\n", b"\n")
    lines = _Lines(b"\n" + data + b"\n")
    if not lines.known():
        return None  # a line this reader does not know (l, p, vp, leading spaces...)
    fi, mi, li = lines.index(4), lines.index(6), lines.index(7)
    if len(fi) == 0 or not np.any(lines.kind == 1):
        return None  # no faces or no vertices: trimesh's point cloud / error paths
    # trimesh finds "mtllib" and "usemtl" anywhere in the text (comments included);
    # only where that means the same as the lines does it read as we do.
    if data.count(b"mtllib") != len(li) or data.count(b"usemtl") != len(mi):
        return None
    names = {lines.text(i)[6:].strip() for i in mi}
    if len(names) > 1 or (names and fi[0] < mi[0]):
        return None  # several meshes in trimesh's grouping
    material = next(iter(names)) if names else None
    block, n = lines.block(1, 2)
    v = _numbers(block, 3 * n, np.float64)
    if v is None:
        return None
    v = v.reshape(n, 3)
    vt = vn = None
    block, n = lines.block(2, 3)
    if n:
        width = len(block[: block.find(b"\n") if n > 1 else len(block)].split())
        vt = _numbers(block, width * n, np.float64) if width >= 2 else None
        if vt is None:
            return None
        vt = vt.reshape(n, width)[:, :2]
    block, n = lines.block(3, 3)
    if n:
        vn = _numbers(block, 3 * n, np.float64)
        if vn is None:
            return None
        vn = vn.reshape(n, 3)
    mtllib = lines.text(li[0])[6:].strip() if len(li) else None

    faces, ftex, fnorm = _faces(*lines.block(4, 2))
    if faces is None:
        return None
    uv = None
    if ftex is not None:
        if fnorm is not None:
            new_faces, mask_v, mask_vt, mask_vn = _unmerge(faces, ftex, fnorm)
        else:
            new_faces, mask_v, mask_vt = _unmerge(faces, ftex)
        try:
            uv = vt[mask_vt]
        except (IndexError, TypeError):
            uv = None  # trimesh drops UVs it cannot index
        verts = v[mask_v].copy()
    elif vn is not None and fnorm is not None:
        new_faces, mask_v, _ = _unmerge(faces, fnorm)
        verts = v[mask_v].copy()
    else:
        used = np.zeros(len(v), dtype=bool)
        used[faces] = True
        inverse = np.zeros(len(v), dtype=np.int64)
        inverse[used] = np.arange(used.sum())
        new_faces, verts = inverse[faces], v[used].copy()
    if new_faces.shape[1] == 4:  # trimesh's quad split: every first half, then every second
        new_faces = np.vstack((new_faces[:, [0, 1, 2]], new_faces[:, [2, 3, 0]]))
    new_faces = new_faces.astype(np.int64)

    known = _trimesh_materials(mtllib, path.parent)
    if known is None:
        return None
    if material is not None and material in known:
        mat = material
    elif uv is not None and len(uv) == len(verts):
        mat = DEFAULT_MATERIAL
    else:
        mat, uv = None, None
    if uv is not None and len(uv) != len(verts):
        uv = None
    libs = [lines.text(i) for i in li]
    # str.splitlines (how obj_materials reads the names) also ends lines at these
    odd = ("\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029")
    libs = None if any(c in line for line in libs for c in odd) else \
        [line.split(None, 1)[1].strip() if len(line.split(None, 1)) > 1 else "" for line in libs]
    return FastOBJ(verts, new_faces, uv, mat, libs)


def _faces(block: bytes, n: int):
    """(faces, tex or None, normals or None), each (F, 3|4) int64 0-based (negatives kept), or Nones.

    ``block``: the ``n`` face lines after ``f ``, newline-separated."""
    first = block[: block.find(b"\n") if n > 1 else len(block)].split()
    groups = len(first)
    if groups not in (3, 4):
        return None, None, None
    slashes = first[0].count(b"/")
    layout = ("v" if slashes == 0 else "vt" if slashes == 1 else "vn" if b"//" in first[0] else "vtn")
    # One space between corners everywhere, so a line's corner count is its spaces + 1.
    if b"  " in block or b" \n" in block or b"\n " in block or block.startswith(b" ") or block.endswith(b" "):
        return None, None, None
    raw = np.frombuffer(block, dtype=np.uint8)
    ends = np.concatenate([np.flatnonzero(raw == 10), [len(raw)]])
    before = np.searchsorted(np.flatnonzero(raw == 32), ends)  # spaces before each line's end
    if len(ends) != n or not np.all(np.diff(before, prepend=0) == groups - 1):
        return None, None, None
    corners = n * groups
    # every corner must have the first one's layout: same slashes, no empty fields but "//"
    if block.count(b"/") != corners * slashes or b"/ " in block or b" /" in block or b"/\n" in block or \
            b"\n/" in block or block.startswith(b"/") or block.endswith(b"/") or b"///" in block or \
            block.count(b"//") != (corners if layout == "vn" else 0):
        return None, None, None
    per = {"v": 1, "vt": 2, "vn": 2, "vtn": 3}[layout]
    arr = _numbers(block.replace(b"/", b" "), corners * per, np.int64)  # as trimesh parses them
    if arr is None:
        return None, None, None
    arr[arr > 0] -= 1
    arr = arr.reshape(n, groups * per)
    idx = np.arange(groups) * per
    faces = arr[:, idx]
    tex = arr[:, idx + 1] if layout in ("vt", "vtn") else None
    norm = arr[:, idx + 1] if layout == "vn" else arr[:, idx + 2] if layout == "vtn" else None
    return faces, tex, norm


def _row_keys(stack: np.ndarray) -> np.ndarray | None:
    """One uint64 per row of small ints, ordered as trimesh orders its row hashes (None if too large)."""
    bits = 64 // stack.shape[1]
    limit = 2 ** (bits - 1) - 1
    if not (stack.max() < limit and stack.min() > -limit):
        return None
    keys = np.zeros(len(stack), dtype=np.uint64)
    for k, col in enumerate((stack.T + (limit + 1)).astype(np.uint64)):
        np.bitwise_xor(keys, col << np.uint64(k * bits), out=keys)
    return keys


def _unmerge(faces: np.ndarray, *attrs: np.ndarray):
    """Split vertices by the distinct (vertex, attribute...) corners, ordered as trimesh orders them.

    Returns (new faces, vertex index per new vertex, attribute index per new vertex...)."""
    stack = np.column_stack([faces.reshape(-1)] + [a.reshape(-1) for a in attrs])
    keys = _row_keys(stack)
    if keys is None:
        raise ValueError("indices too large for the fast path")
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    pairs = stack[first]
    order = pairs[:, 0].argsort()
    pairs = pairs[order]
    remap = np.zeros(len(order), dtype=np.int64)
    remap[order] = np.arange(len(order))
    new_faces = remap[inverse.reshape(-1)].reshape((-1, faces.shape[1]))
    return (new_faces, *pairs.T)


def _trimesh_materials(name: str | None, root: Path) -> set[str] | None:
    """Names of the materials trimesh loads (from the first ``mtllib``, named ``name``), or None
    where its MTL reading could go a way this reader does not follow."""
    if name is None:
        return set()
    if not name or "/" in name or "\\" in name or name.startswith("."):
        return None
    f = root / name
    if not f.is_file():
        return set() if not (root / os.path.split(name)[-1]).exists() else None
    try:
        mtl = f.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    names: set[str] = set()
    seen = False
    for line in str.splitlines(mtl.strip()):
        split = line.strip().split()
        if len(split) <= 1:
            continue
        key = split[0].lower()
        if key == "newmtl":
            names.add(" ".join(split[1:]))
            seen = True
        elif key in _MTL_RESERVED:
            return None
        elif key in ("kd", "ka", "ks"):
            try:
                vals = [float(x) for x in split[1:]]
            except ValueError:
                return None
            if len(vals) not in (3, 4) or not all(0.0 <= x <= 1.0 for x in vals):
                return None
        elif key == "ns" and seen:
            try:
                [float(x) for x in split[1:]]
            except ValueError:
                return None
    return names
