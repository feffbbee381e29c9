"""The pipeline's input: read a mesh from whatever was given, and check it can be rigged.

Every input that cannot be rigged raises one :class:`autorig.errors.MeshInputError` kind
(its ``exit_code`` is what ``autorig rig`` returns; :data:`autorig.errors.EXIT_CODES`),
whatever reader failed and however; problems that still allow a rig (several shells,
non-manifold edges, holes) are facts of :class:`autorig.stages.MeshStats` and become
warnings (:func:`mesh_warnings`).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from autorig.errors import (
    DegenerateMeshError,
    InputError,
    MeshInputError,
    NoMeshError,
    NonFiniteError,
    PointCloudError,
    TooThinError,
    UnreadableInputError,
    short_line,
)
from autorig.stages import MeshStats

#: Extensions the mesh loader reads.
SUPPORTED_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".fbx")


def read_input(mesh_or_path):
    """(verts, faces, up_axis or None, source name, look or None, unit_meters or None) from
    any accepted input."""
    if isinstance(mesh_or_path, (str, Path)):
        path = Path(mesh_or_path)
        v, f, up, look, unit = _load_path(path)
        return v, f, up, str(path), look, unit
    if isinstance(mesh_or_path, tuple) and len(mesh_or_path) == 2:
        v, f = mesh_or_path
        return np.asarray(v), np.asarray(f), None, "in-memory mesh", None, None
    if hasattr(mesh_or_path, "verts") and hasattr(mesh_or_path, "faces"):  # autorig.io.mesh.Mesh
        return (np.asarray(mesh_or_path.verts), np.asarray(mesh_or_path.faces),
                getattr(mesh_or_path, "up_axis", None), str(getattr(mesh_or_path, "source", "mesh")),
                getattr(mesh_or_path, "look", None), getattr(mesh_or_path, "unit_meters", None))
    if hasattr(mesh_or_path, "vertices") and hasattr(mesh_or_path, "faces"):  # trimesh
        return np.asarray(mesh_or_path.vertices), np.asarray(mesh_or_path.faces), None, "trimesh", None, None
    raise InputError(f"cannot rig an object of type {type(mesh_or_path).__name__}")


def _load_path(path: Path):
    """Read a mesh file, classifying failures into the exit-code errors."""
    name = path.name
    if not path.exists():
        raise UnreadableInputError(f"{path}: no such file")
    if path.is_dir():
        raise UnreadableInputError(f"{path}: is a folder, not a mesh file")
    if not os.access(path, os.R_OK):
        raise UnreadableInputError(f"{path}: permission denied")
    ext = path.suffix.lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise UnreadableInputError(f"{name}: unsupported format {ext or '(no extension)'!r}; "
                                   f"expected one of {', '.join(SUPPORTED_EXTENSIONS)}")
    if path.stat().st_size == 0:
        raise UnreadableInputError(f"{name}: the file is empty (0 bytes)")
    from autorig.io.mesh import load_mesh

    try:
        mesh = load_mesh(path)
    except MeshInputError:
        raise
    except InputError as e:
        err = _classify_load_error(path, e)
        if isinstance(err, NoMeshError) and ext in (".obj", ".off") and _looks_binary(path):
            # Text readers skip lines they do not understand, so garbage reads as "empty".
            err = UnreadableInputError(f"{name}: not a text {ext[1:].upper()} file (binary or corrupt content)")
        raise err from None
    except (OSError, ValueError, KeyError, IndexError, TypeError, AttributeError, RuntimeError,
            UnicodeDecodeError, EOFError, MemoryError) as e:
        # Third-party readers signal corrupt files in many ways; all mean "unreadable".
        raise UnreadableInputError(f"{name}: cannot read the file ({type(e).__name__}: {short_line(e)})") from None
    return (np.asarray(mesh.verts), np.asarray(mesh.faces), getattr(mesh, "up_axis", None), getattr(mesh, "look", None),
            getattr(mesh, "unit_meters", None))


def _looks_binary(path: Path, n: int = 4096) -> bool:
    """Whether the file's start is mostly not text (NULs or many control bytes)."""
    with open(path, "rb") as fh:
        head = fh.read(n)
    if not head:
        return False
    if b"\x00" in head:
        return True
    text = sum(32 <= b < 127 or b in (9, 10, 13) for b in head)
    return text < 0.9 * len(head)


def _classify_load_error(path: Path, e: InputError) -> MeshInputError:
    """Map a loader's InputError onto an exit-code error by what it says."""
    msg = short_line(e, 300)
    low = msg.lower()
    if isinstance(e, MeshInputError):
        return e
    if any(k in low for k in ("cannot read", "reader failed", "did not finish", "no such file", "unsupported")):
        return UnreadableInputError(msg)
    code = getattr(e, "exit_code", None)
    for cls in (UnreadableInputError, NoMeshError, DegenerateMeshError, NonFiniteError, PointCloudError,
                TooThinError):
        if code == cls.exit_code:
            return cls(msg)
    if "point cloud" in low or "no faces" in low:
        return PointCloudError(msg)
    if "no mesh" in low or "no geometry" in low or "contains no" in low:
        return NoMeshError(msg)
    if "nan" in low or "non-finite" in low or "infinite" in low:
        return NonFiniteError(msg)
    if "degenerate" in low or "empty mesh" in low or "no vertices" in low:
        return DegenerateMeshError(msg)
    return UnreadableInputError(msg)


def edge_face_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (E, 2) of a triangle list and how many faces share each."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    # One int64 key per edge: a 1-D unique is several times faster than unique(axis=0).
    n = int(f.max()) + 1 if f.size else 1
    keys, counts = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    return np.stack([keys // n, keys % n], axis=1), counts


def count_shells(n_verts: int, faces: np.ndarray) -> int:
    """Number of face-connected components (isolated vertices not counted)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return 0
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n_verts, n_verts))
    _, lab = connected_components(g, directed=False)
    return int(len(np.unique(lab[f[:, 0]])))


def validate_mesh(verts: np.ndarray, faces: np.ndarray, source: str = "input") -> tuple[np.ndarray, np.ndarray]:
    """Raise the right :class:`MeshInputError` for a mesh that cannot be rigged.

    Returns the vertices as float64 and the faces as int64 with unreferenced
    vertices kept (their weights come from the nearest surface) and zero-area
    triangles kept (they are harmless for every stage).
    """
    v = np.asarray(verts)
    f = np.asarray(faces)
    if v.ndim != 2 or (v.size and v.shape[1] != 3):
        raise DegenerateMeshError(f"{source}: vertices have shape {v.shape}, expected (V, 3)")
    if len(v) == 0:
        raise DegenerateMeshError(f"{source}: the mesh is empty (0 vertices)")
    v = v.astype(np.float64)
    if not np.all(np.isfinite(v)):
        bad = int((~np.isfinite(v)).any(1).sum())
        raise NonFiniteError(f"{source}: {bad} of {len(v)} vertices have NaN or infinite coordinates")
    if f.size == 0:
        raise PointCloudError(f"{source}: {len(v)} vertices but no faces (a point cloud); autorig needs a surface mesh")
    if f.ndim != 2 or f.shape[1] != 3:
        raise DegenerateMeshError(f"{source}: faces have shape {f.shape}, expected triangles (F, 3)")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise DegenerateMeshError(f"{source}: face indices out of range for {len(v)} vertices")
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    ext = float(np.ptp(v[np.unique(f)], axis=0).max())
    if not ext > 0 or not area2.max() > 1e-12 * ext * ext:
        raise DegenerateMeshError(f"{source}: the mesh is degenerate (its {len(f)} faces have no area)")
    return v, f


def check_thickness(net_verts: np.ndarray, faces: np.ndarray, source: str = "input") -> None:
    """Raise :class:`TooThinError` for a mesh (network frame, (V, 3) and (F, 3)) thinner than
    half a voxel of the coarsest grid used: nothing encloses volume below it."""
    thin, _ = thickness(net_verts[np.unique(faces)])
    if thin < 0.5 / 64:
        raise TooThinError(f"{source}: the mesh is too thin to voxelise (thickness {thin:.2g} of its size); "
                           "autorig needs a closed or nearly closed body")


def thickness(verts: np.ndarray) -> tuple[float, float]:
    """(smallest, largest) extent along the principal axes of a point set."""
    c = verts - verts.mean(0)
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
    p = c @ vt.T
    ext = np.ptp(p, axis=0)
    return float(ext.min()), float(ext.max())


def mesh_stats(verts, faces, norm, up, work_v, work_f, base_v=None, base_f=None) -> MeshStats:
    """The input's :class:`MeshStats`.

    Args:
        verts: (V, 3) file frame; faces: (F, 3); norm: its Normalization; up: the up axis used.
        work_v, work_f: the networks' working mesh; base_v, base_f: the welded mesh, or None.
    """
    # Topology facts come from the welded mesh: a triangle soup is not "6000 shells".
    topo_f = faces if base_f is None else base_f
    n_topo = len(verts) if base_v is None else len(base_v)
    edges, counts = edge_face_counts(topo_f)
    tri = verts[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    ext = float(np.ptp(verts, axis=0).max())
    out = verts @ norm.rotation.T
    return MeshStats(
        vertices=int(len(verts)), faces=int(len(faces)), shells=count_shells(n_topo, topo_f),
        non_manifold_edges=int((counts > 2).sum()), boundary_edges=int((counts == 1).sum()),
        degenerate_faces=int((area2 <= 1e-12 * ext * ext).sum()),
        bbox_min=[float(x) for x in verts.min(0)], bbox_max=[float(x) for x in verts.max(0)],
        height=float(np.ptp(out[:, 1])), up_axis=up,
        working_vertices=int(len(work_v)), working_faces=int(len(work_f)),
    )


def mesh_warnings(s: MeshStats, max_vertices: int | None = None) -> list[str]:
    """What the input's stats tell the user, one line each (``max_vertices``: the decimation's target)."""
    w = []
    if max_vertices is not None and s.working_vertices > max_vertices:
        w.append(f"decimation stopped at {s.working_vertices} vertices (asked for {max_vertices}); "
                 "the networks ran on that many")
    if s.shells > 1:
        w.append(f"the mesh has {s.shells} separate shells (clothes, eyes or accessories are fine; "
                 "loose parts far from the body may be skinned poorly)")
    if s.non_manifold_edges:
        w.append(f"the mesh has {s.non_manifold_edges} non-manifold edges (shared by more than two faces)")
    if s.boundary_edges:
        w.append(f"the mesh is open ({s.boundary_edges} boundary edges); holes are filled for the volume")
    if s.degenerate_faces:
        w.append(f"{s.degenerate_faces} faces have zero area")
    return w
