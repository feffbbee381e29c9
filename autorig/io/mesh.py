"""Static mesh input: one triangle mesh in file units, as posed in the file.

OBJ, PLY, STL, OFF and GLB/glTF go through trimesh (scene node transforms applied,
all geometry concatenated; the common OBJs through :mod:`autorig.io.obj_fast`, which
gives the same arrays without importing trimesh); FBX goes through ufbx (all mesh instances merged, skinned
meshes as the file's stored pose deforms them). Every failure is an
:class:`~autorig.errors.InputError` with one readable line.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autorig.errors import InputError

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".fbx")
UP_AXES = ("X", "-X", "Y", "-Y", "Z", "-Z")


@dataclass
class Mesh:
    """A triangle mesh.

    Attributes:
        verts: (V, 3) float64 positions in file units.
        faces: (F, 3) int64 vertex indices.
        up_axis: the file's up axis ("Y", "-Z", ...) or "unknown" when the format does
            not record one (use :func:`guess_up_axis`).
        source: the path it was read from.
        look: the primitives, UVs, colours, materials and textures over these vertices
            (:class:`autorig.io.materials.Look`), or None where the format has none.
        unit_meters: metres per file unit as the file states it (glTF: 1, by the spec;
            FBX: its UnitScaleFactor, 0.01 for centimetres), None where the format has no
            unit (OBJ, PLY, STL, OFF).
    """

    verts: np.ndarray
    faces: np.ndarray
    up_axis: str = "unknown"
    source: str = ""
    look: object = None
    unit_meters: float | None = None

    @property
    def num_vertices(self) -> int:
        return int(len(self.verts))

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        return self.verts.min(axis=0), self.verts.max(axis=0)


def validate_mesh(verts: np.ndarray, faces: np.ndarray, source: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Check and canonicalise a triangle mesh; raises InputError on unusable input."""
    where = f"{source}: " if source else ""
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces)
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise InputError(f"{where}the mesh has no vertices")
    if faces.size == 0:
        raise InputError(f"{where}the mesh has no faces (a point cloud cannot be rigged)")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"{where}faces must be triangles, got shape {faces.shape}")
    if not np.isfinite(verts).all():
        bad = int((~np.isfinite(verts)).any(axis=1).sum())
        raise InputError(f"{where}{bad} vertices have NaN or infinite coordinates")
    faces = faces.astype(np.int64)
    if faces.min() < 0 or faces.max() >= len(verts):
        raise InputError(f"{where}face indices out of range (0..{len(verts) - 1})")
    return verts, faces


def guess_up_axis(verts: np.ndarray, faces: np.ndarray | None = None) -> str:
    """Guess the up axis of a standing biped (positive direction assumed: head up).

    The up axis is one of the two largest bounding-box extents (height and arm span
    are similar in a T-pose). Along the span the surface concentrates in the torso
    with thin arms out to the sides; along the height it is spread from feet to head.
    So of the two, the one whose (area-weighted) coordinate distribution has the
    lower kurtosis is taken as up.

    Args:
        verts: (V, 3) positions.
        faces: (F, 3) triangles, optional; with them, face centroids weighted by area
            are used instead of vertices (robust to uneven tessellation).
    Returns:
        "X", "Y" or "Z".
    """
    v = np.asarray(verts, dtype=np.float64)
    if faces is not None and len(faces):
        tri = v[np.asarray(faces)]
        pts = tri.mean(axis=1)
        w = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    else:
        pts, w = v, np.ones(len(v))
    if w.sum() <= 0:
        pts, w = v, np.ones(len(v))
    w = w / w.sum()
    ext = v.max(axis=0) - v.min(axis=0)
    two = np.argsort(-ext)[:2]
    if ext[two[1]] < 0.8 * ext[two[0]]:
        return "XYZ"[two[0]]  # one dominant extent: that is the height
    kurt = []
    for a in two:
        x = pts[:, a]
        m = (w * x).sum()
        var = (w * (x - m) ** 2).sum()
        kurt.append((w * (x - m) ** 4).sum() / max(var * var, 1e-30))
    return "XYZ"[two[int(np.argmin(kurt))]]


def _load_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    if path.suffix.lower() == ".obj":
        from autorig.io.obj_fast import read_obj_fast

        fast = read_obj_fast(path)  # the same arrays trimesh gives, without importing it
        if fast is not None:
            return fast.verts, fast.faces, "unknown"
    import trimesh

    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise InputError(f"{path}: cannot read {path.suffix[1:].upper()} ({type(e).__name__}: {e})") from None
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InputError(f"{path}: the file contains no mesh")
        meshes = []
        for node in loaded.graph.nodes_geometry:
            T, gname = loaded.graph[node]
            g = loaded.geometry[gname]
            if isinstance(g, trimesh.Trimesh) and len(g.faces):
                g = g.copy()
                g.apply_transform(T)
                meshes.append(g)
        if not meshes:
            if any(isinstance(g, trimesh.PointCloud) for g in loaded.geometry.values()):
                raise InputError(f"{path}: the file holds a point cloud without faces")
            raise InputError(f"{path}: the file contains no triangle mesh")
        verts = np.concatenate([m.vertices for m in meshes])
        offs = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        faces = np.concatenate([m.faces + o for m, o in zip(meshes, offs)])
    elif isinstance(loaded, trimesh.Trimesh):
        verts, faces = np.asarray(loaded.vertices), np.asarray(loaded.faces)
    elif isinstance(loaded, trimesh.PointCloud):
        raise InputError(f"{path}: the file holds a point cloud without faces")
    else:
        raise InputError(f"{path}: the file contains no triangle mesh ({type(loaded).__name__})")
    up = "Y" if path.suffix.lower() in (".glb", ".gltf") else "unknown"  # glTF is Y-up by spec
    return verts, faces, up


def _load_fbx(path: Path) -> tuple[np.ndarray, np.ndarray, str, float]:
    from autorig.io.fbx import read_fbx_scene, unit_meters

    d = read_fbx_scene(path, anim=False)
    n = int(d["num_instances"])
    verts, faces, off = [], [], 0
    for k in range(n):
        v = d[f"inst{k}_posed"]
        f = d[f"inst{k}_faces"]
        if len(f) == 0:
            continue
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    if not verts:
        raise InputError(f"{path}: the file contains no mesh")
    return np.concatenate(verts), np.concatenate(faces), str(d["up_axis"]), unit_meters(d)


def load_mesh(path: str | Path) -> Mesh:
    """Read one triangle mesh, as posed in the file, in file units.

    Raises:
        InputError: missing/unreadable file, unsupported format, no mesh, empty mesh,
            NaN coordinates, a point cloud without faces.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(
            f"{path}: unsupported mesh format {suffix or '(no extension)'!r}; expected one of "
            + ", ".join(s[1:].upper() for s in MESH_SUFFIXES)
        )
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty")
    from autorig.io.look_readers import read_with_look

    # The look readers return (verts, faces, up, look): glTF as its scene draws it (skins
    # applied), FBX and OBJ with their UVs, materials and textures.
    loaded = read_with_look(path, suffix)
    if loaded is not None:
        verts, faces, up, look, unit = loaded
    elif suffix == ".fbx":
        verts, faces, up, unit = _load_fbx(path)
        look = None
    else:
        verts, faces, up = _load_trimesh(path)
        look, unit = None, None
    verts, faces = validate_mesh(verts, faces, str(path))
    return Mesh(verts=verts, faces=faces, up_axis=up, source=str(path), look=look, unit_meters=unit)


def connected_components(verts: np.ndarray, faces: np.ndarray, merge_tol: float = 0.0) -> int:
    """Number of connected surface pieces; coincident vertices (seam splits) are merged."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    key = np.round(v / merge_tol) if merge_tol > 0 else v
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    f = inv[f]
    n = int(inv.max()) + 1
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    used = np.zeros(n, bool)
    used[f.reshape(-1)] = True
    ncomp, labels = cc(g, directed=False)
    return int(len(np.unique(labels[used])))
