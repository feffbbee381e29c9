"""The rigging pipeline: a posed mesh in, a T-pose mesh skinned to the 22 joints out.

Stages (docs/DESIGN.md, "The flow a mesh takes"), each returning a small dataclass:

1. :meth:`Pipeline.load`      -> :class:`PreparedMesh`  (validation, network frame, decimated working copy)
2. :meth:`Pipeline.voxelise`  -> :class:`SDFStage`      (SDF grid of the working mesh)
3. :meth:`Pipeline.joints`    -> :class:`Joints`        (JointNet heatmaps, decoded)
4. :meth:`Pipeline.rotations` -> :class:`Rotations`     (RotNet 6D -> matrices)
5. :meth:`Pipeline.bind`      -> :class:`BindSkeleton`  (bind joints from the posed skeleton)
6. :meth:`Pipeline.features`  -> :class:`BoneDistances` (volumetric geodesics from the *predicted* joints)
7. :meth:`Pipeline.skin`      -> :class:`Weights`       (SkinNet, filter, transfer to full resolution)
8. :meth:`Pipeline.unpose`    -> :class:`Unposed`       (exact inverse LBS, feet on the ground)
   :meth:`Pipeline.check`     -> ``(Attempt, SelfCheck)`` (:mod:`autorig.selfcheck`: verdict, weight repair)
9. :meth:`Pipeline.finish`    -> :class:`RigResult`     (back to file units)

**Output frame.** Results are in *file units* with **Y up**: ``x_out = R_up @ x_file``
where ``R_up`` is the up-axis rotation (identity for a Y-up file, so the output then
matches the file exactly). glTF requires Y up and OBJ/BVH conventionally use it, so
every exporter shares this one frame; ``RigResult.normalization`` maps it back.

Meshes with more than ``max_vertices`` vertices run the networks on a decimated copy;
the weights are transferred back to every original vertex and the original,
full-resolution mesh is the one unposed and exported.

Problems with the input that still allow a rig (several shells, non-manifold edges,
holes, a skeleton that does not look bipedal) become ``RigResult.warnings``; inputs
that cannot be rigged raise a :class:`MeshInputError` subclass whose ``exit_code``
the CLI returns (see :data:`EXIT_CODES`).
"""
from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from autorig.errors import InputError
from autorig.geometry.mesh_ops import weld
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS
from autorig.stages import (  # noqa: F401 - the stage types are part of the pipeline's interface
    OUTSIDE_TOLERANCE,
    BindSkeleton,
    BoneDistances,
    Joints,
    Rotations,
    SDFStage,
    Weights,
)

# ----------------------------------------------------------------------------------
# Errors and exit codes
# ----------------------------------------------------------------------------------


class MeshInputError(InputError):
    """An input that cannot be rigged; ``exit_code`` is what ``autorig rig`` returns."""

    exit_code = 1


class UnreadableInputError(MeshInputError):
    """The file is missing, unreadable, empty, truncated or of an unsupported format."""

    exit_code = 3


class NoMeshError(MeshInputError):
    """The file parses but holds no mesh geometry."""

    exit_code = 4


class DegenerateMeshError(MeshInputError):
    """The mesh is empty or degenerate (no area: all triangles collinear, or zero size)."""

    exit_code = 5


class NonFiniteError(MeshInputError):
    """Vertex coordinates are NaN or infinite."""

    exit_code = 6


class PointCloudError(MeshInputError):
    """Vertices but no faces."""

    exit_code = 7


class TooThinError(MeshInputError):
    """The mesh encloses no volume at the voxel grid's resolution (a plane, a sheet)."""

    exit_code = 8


#: Exit codes of ``autorig rig`` (and ``demo`` / ``animate``), documented in one place.
EXIT_CODES: dict[int, str] = {
    0: "success (warnings, if any, are printed and written to report.json)",
    1: "other input or configuration error (one line on stderr)",
    2: "usage error (bad options or arguments)",
    3: "unreadable file: missing, empty, truncated, corrupt or unsupported format",
    4: "no mesh in the file",
    5: "empty or degenerate mesh (no area)",
    6: "NaN or infinite vertex coordinates",
    7: "point cloud: vertices but no faces",
    8: "mesh too thin to voxelise (encloses no volume)",
    9: "bad --joints file: unknown name, NaN, a joint given twice, or far outside the mesh",
    10: "with --strict: the rig was written but its self-check verdict is failed",
}

#: Extensions the mesh loader reads.
SUPPORTED_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".fbx")

# ----------------------------------------------------------------------------------
# Stage dataclasses
# ----------------------------------------------------------------------------------


@dataclass
class MeshStats:
    """Facts about the input mesh, for report.json and the warnings."""

    vertices: int
    faces: int
    shells: int
    non_manifold_edges: int
    boundary_edges: int
    degenerate_faces: int
    bbox_min: list[float]
    bbox_max: list[float]
    height: float  # output-frame (Y-up) extent along Y, file units
    up_axis: str
    working_vertices: int  # vertices the networks saw (after decimation)
    working_faces: int


@dataclass
class PreparedMesh:
    """Stage 1: the validated input, its network frame and the networks' working copy.

    Attributes:
        file_verts: (V, 3) vertices as in the file.
        faces: (F, 3) int64 triangles of the full-resolution mesh.
        normalization: file -> network frame.
        net_verts: (V, 3) full-resolution mesh in the network frame.
        base_verts, base_faces, base_index: the mesh with coincident vertices welded
            (``net_verts == base_verts[base_index]``); it is what gets decimated.
        work_verts: (W, 3) working (possibly decimated) mesh, network frame.
        work_faces: (G, 3).
        decimated: whether the working mesh differs from the full one.
        stats: :class:`MeshStats`.
    """

    file_verts: np.ndarray
    faces: np.ndarray
    normalization: object
    net_verts: np.ndarray
    work_verts: np.ndarray
    work_faces: np.ndarray
    decimated: bool
    stats: MeshStats
    source: str = ""
    base_verts: np.ndarray | None = None
    base_faces: np.ndarray | None = None
    base_index: np.ndarray | None = None
    #: the input's primitives, UVs and materials over ``file_verts`` (autorig.io.materials.Look), or None
    look: object = None
    #: metres per file unit as the file states it; None where the format has no unit
    unit_meters: float | None = None

    def __post_init__(self):
        if self.base_verts is None:
            self.base_verts, self.base_faces = self.net_verts, self.faces
            self.base_index = np.arange(len(self.net_verts))


@dataclass
class Unposed:
    """Stage 8: the T-pose mesh (V, 3) and bind joints (22, 3), network frame, feet on y = 0.

    ``weights`` (V, 22) are the final weights: the inverse LBS may replace a vertex's
    blend by its dominant joint where the blend is (near) singular, and the exporters
    must use exactly the weights the mesh was unposed with.
    """

    verts: np.ndarray
    bind_joints: np.ndarray
    weights: np.ndarray
    ground_shift: float
    singular_vertices: int


@dataclass
class RigResult:
    """Everything the exporters need, in the output frame (file units, Y up).

    Attributes:
        input_verts: (V, 3) the input mesh, output frame.
        faces: (F, 3) int64.
        posed_joints: (22, 3) predicted joints on the input.
        global_rot: (22, 3, 3) bind -> posed global rotations.
        bind_joints: (22, 3) T-pose joints (feet on the input's ground).
        weights: (V, 22) skin weights, rows sum to 1, at most 3 influences.
        unposed_verts: (V, 3) T-pose mesh.
        normalization: file -> network frame (``rotation`` maps file to output axes).
        stats, warnings, timings (seconds per stage), source.
    """

    input_verts: np.ndarray
    faces: np.ndarray
    posed_joints: np.ndarray
    global_rot: np.ndarray
    bind_joints: np.ndarray
    weights: np.ndarray
    unposed_verts: np.ndarray
    normalization: object
    stats: MeshStats
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    source: str = ""
    weights_source: str = ""
    confidence: np.ndarray | None = None
    #: the input's primitives, UVs, colours and materials over these vertices
    #: (:class:`autorig.io.materials.Look`, carried unchanged from the loader), or None
    look: object = None
    #: the joints given by hand (``--joints``), in skeleton order; () for an automatic rig
    given_joints: tuple[str, ...] = ()
    #: (22, 3) output frame: the automatic rig's posed joints, when known and joints were given
    automatic_joints: np.ndarray | None = None
    #: metres per file unit as the input states it (FBX: 0.01 for centimetres; glTF: 1);
    #: None where the format has no unit. Only the glTF output is scaled by it
    #: (:attr:`gltf_scale`): glTF's unit is the metre.
    unit_meters: float | None = None
    #: the self-check of the rig (:class:`autorig.selfcheck.stage.SelfCheck`), or None when off
    selfcheck: object = None

    @property
    def gltf_scale(self) -> float:
        """The factor the glTF output's positions get so that they are in metres (1 when
        the input's unit is unknown: such files are taken as metres)."""
        return float(self.unit_meters) if self.unit_meters else 1.0

    @property
    def verdict(self) -> str | None:
        """``good``, ``check`` or ``failed`` (:mod:`autorig.selfcheck`), or None without a self-check."""
        return None if self.selfcheck is None else self.selfcheck.verdict.verdict

    @property
    def local_rot(self) -> np.ndarray:
        """(22, 3, 3) local rotations ``L_j = R_parent^T R_j`` of the input pose."""
        from autorig.geometry.kinematics import global_to_local

        return global_to_local(self.global_rot, list(PARENTS))

    @property
    def height(self) -> float:
        """Bind (T-pose) mesh height in file units."""
        return float(np.ptp(self.unposed_verts[:, 1]))

    def lbs_matrices(self) -> np.ndarray:
        """(22, 4, 4) skinning matrices taking the T-pose to the input pose."""
        from autorig.geometry.kinematics import lbs_matrices

        return lbs_matrices(self.global_rot, self.posed_joints, self.bind_joints)

    def reposed_verts(self) -> np.ndarray:
        """(V, 3) the T-pose mesh skinned back into the input pose (== input, up to round-off)."""
        from autorig.geometry.kinematics import lbs

        return lbs(self.unposed_verts, self.weights, self.lbs_matrices())

    def to_output(self, x: np.ndarray) -> np.ndarray:
        """File-frame points (..., 3) -> output frame."""
        return np.asarray(x, dtype=np.float64) @ self.normalization.rotation.T


# ----------------------------------------------------------------------------------
# Mesh checks
# ----------------------------------------------------------------------------------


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


def thickness(verts: np.ndarray) -> tuple[float, float]:
    """(smallest, largest) extent along the principal axes of a point set."""
    c = verts - verts.mean(0)
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
    p = c @ vt.T
    ext = np.ptp(p, axis=0)
    return float(ext.min()), float(ext.max())


# ----------------------------------------------------------------------------------
# Atomic output
# ----------------------------------------------------------------------------------

#: Written into every output folder, so a rerun knows it may replace the folder.
OUTPUT_MARKER = ".autorig-output"
_OUR_MARKERS = (OUTPUT_MARKER, "report.json", "rigged.glb", "unposed.obj")


@contextmanager
def atomic_output_dir(outdir: str | Path) -> Iterator[Path]:
    """Write a folder atomically: yields a temporary folder next to ``outdir``.

    On normal exit the temporary folder replaces ``outdir`` (an earlier autorig output
    there is replaced; any other non-empty folder is refused before anything is
    written). On an exception the temporary folder is removed and ``outdir`` is left
    as it was, so a failed run never leaves a half-written output.
    """
    import shutil
    import tempfile

    outdir = Path(outdir).absolute()
    if outdir.exists():
        if not outdir.is_dir():
            raise InputError(f"{outdir} exists and is not a folder")
        entries = list(outdir.iterdir())
        if entries and not any((outdir / m).exists() for m in _OUR_MARKERS):
            raise InputError(f"{outdir} exists and is not an autorig output folder; choose another -o")
    parent = outdir.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.tmp-", dir=parent))
    try:
        yield tmp
        (tmp / OUTPUT_MARKER).write_text("written by autorig; a rerun with this folder as output replaces it\n")
        # mkdtemp/mkstemp create private (0700/0600) entries; give the result the
        # permissions an ordinary file written by this user would have.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        for f in tmp.rglob("*"):
            os.chmod(f, (0o777 if f.is_dir() else 0o666) & ~umask)
        if outdir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.old-", dir=parent))
            os.replace(outdir, old / "x")
            os.replace(tmp, outdir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, outdir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextmanager
def atomic_output_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path in ``path``'s folder; it replaces ``path`` on success only."""
    import tempfile

    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# ----------------------------------------------------------------------------------
# Networks
# ----------------------------------------------------------------------------------


def _timed(timings: dict, name: str):
    class _T:
        def __enter__(self):
            self.t = time.perf_counter()

        def __exit__(self, *exc):
            timings[name] = timings.get(name, 0.0) + time.perf_counter() - self.t
            return False

    return _T()


# ----------------------------------------------------------------------------------
# The pipeline
# ----------------------------------------------------------------------------------

#: Left/right bone length ratio above this is reported as an asymmetric skeleton.
ASYMMETRY_RATIO = 1.5
#: A vertex whose blended skinning matrix has |det| below this is bound rigidly to its
#: dominant joint: blends of rotations far apart shrink space (two joints 50/50 and
#: 145 degrees apart give det ~ 0.1), and inverting them throws vertices far out.
SINGULAR_DET = 0.1
#: Minimum number of inside voxels for a mesh to count as having a volume.
MIN_INSIDE_VOXELS = 8


class Pipeline:
    """Rig posed meshes.

    Args:
        weights: None for the shipped weights (``autorig.weights.load_default_weights``),
            a folder with ``jointnet.pt``, ``rotnet.pt`` and ``skinnet.pt`` (and, used when
            present, ``facingnet.pt``), or a
            :class:`Models` (any object with its ``predict_*`` methods and ``resolution``).
        device: torch device for the networks.
        max_vertices: meshes with more vertices run the networks on a decimated copy.
        resolution: SDF grid resolution; None uses the one JointNet was trained at.
        threads: torch intra-op threads, set when the networks load (None leaves torch's setting).
        overlap: in :meth:`run`, compute on a second thread what does not wait for the
            networks (SkinNet's neighbour tables, the weight transfer's closest points,
            the mirrored half of JointNet's test-time views) while the main thread runs
            the SDF and the networks, and the geodesics' joint-independent half while
            JointNet runs. The results are bit-identical either way. The helper's
            Python-level work (the transfer's R-tree queries) holds the GIL and slows the
            SDF about as much as it saves, so on the 2-core machine the warm total moved
            between 0.9x and 1.17x of the sequential one from run to run; it is best off
            where every core already has a rig of its own (``autorig rig --jobs`` as many
            as cores).
        reuse_mesh: keep the last input file's loaded mesh and SDF, and reuse them while the
            file (path, size, modification time) and the up axis are unchanged: the viewer's
            re-rigs of one character differ in the joints only.
    """

    def __init__(self, weights: str | Path | None = None, device: str = "cpu", max_vertices: int = 8000,
                 resolution: int | None = None, threads: int | None = None, overlap: bool = True,
                 reuse_mesh: bool = False, self_check: bool = True, repair_weights: bool = True,
                 second_try: bool = False, second_try_candidates=None, selfcheck_rules=None):
        self.weights = weights
        self.self_check = bool(self_check)
        self.repair_weights = bool(repair_weights)
        self.second_try = bool(second_try)
        from autorig.selfcheck.stage import CANDIDATES

        self.second_try_candidates = tuple(CANDIDATES if second_try_candidates is None else second_try_candidates)
        self._rules = selfcheck_rules
        self.reuse_mesh = bool(reuse_mesh)
        # reuse_mesh: {"key", "prep": PreparedMesh, "sdf": SDFStage, and the joint-independent
        # helpers run() computes from them ("tables", "transfer", "readout")}
        self._mesh_memo: dict | None = None
        self.threads = threads
        self.overlap = bool(overlap)
        self.device = device
        self.max_vertices = int(max_vertices)
        if self.max_vertices < 100:
            raise InputError(f"max_vertices must be at least 100, got {max_vertices}")
        self._resolution = resolution
        self._models = None

    # ------------------------------------------------------------------ models

    @property
    def models(self) -> "Models":
        if self._models is None:
            if self.threads:
                import torch

                torch.set_num_threads(int(self.threads))
            if all(hasattr(self.weights, m) for m in ("predict_joints", "predict_rotations", "predict_weights")):
                self._models = self.weights  # a Models (or any object with its interface)
            else:
                self._models = _load_models(self.weights, self.device)
        return self._models

    @property
    def resolution(self) -> int:
        if self._resolution is not None:
            return int(self._resolution)
        return int(self.models.resolution)

    # ------------------------------------------------------------------ stages

    def load(self, mesh_or_path, up_axis: str | None = None, timings: dict | None = None) -> PreparedMesh:
        """Stage 1: read (if a path), validate, normalise and decimate (timed as ``decimate``)."""
        key = self._memo_key(mesh_or_path, up_axis)
        if key is not None and self._mesh_memo is not None and self._mesh_memo["key"] == key:
            return self._mesh_memo["prep"]
        prep = self._load(mesh_or_path, up_axis, timings)
        if key is not None:
            self._mesh_memo = {"key": key, "prep": prep}
        return prep

    def _memo_key(self, mesh_or_path, up_axis):
        """What identifies an input file for ``reuse_mesh`` (None: not reused)."""
        if not self.reuse_mesh or not isinstance(mesh_or_path, (str, Path)):
            return None
        try:
            st = Path(mesh_or_path).stat()
            return (str(Path(mesh_or_path).resolve()), st.st_size, st.st_mtime_ns, str(up_axis), self.max_vertices,
                    self._resolution)
        except OSError:
            return None

    def _load(self, mesh_or_path, up_axis: str | None = None, timings: dict | None = None) -> PreparedMesh:
        verts, faces, file_up, source, look, unit = _read_input(mesh_or_path)
        verts, faces = validate_mesh(verts, faces, source)
        if up_axis:
            up = str(up_axis)
        elif file_up and str(file_up).upper().lstrip("+") in ("X", "Y", "Z", "-X", "-Y", "-Z"):
            up = str(file_up)
        else:
            # Formats like OBJ/PLY/STL record no up axis: guess it from the shape.
            from autorig.io.mesh import guess_up_axis

            up = guess_up_axis(verts, faces)
        up = up.upper().lstrip("+")
        # Imported only now: torch comes with the geometry package, and bad files should
        # fail fast, before paying for it.
        from autorig.geometry.normalize import fit_normalization

        norm = fit_normalization(verts, up_axis=up)
        net = norm.apply(verts)
        thin, _ = thickness(net[np.unique(faces)])
        # Half a voxel of the coarsest grid we would use: nothing encloses volume below it.
        if thin < 0.5 / 64:
            raise TooThinError(f"{source}: the mesh is too thin to voxelise (thickness {thin:.2g} of its size); "
                               "autorig needs a closed or nearly closed body")
        # Formats like STL store a triangle soup: weld coincident vertices so the networks
        # see one connected surface (results map back through base_index).
        base_v, base_f, base_index = weld(net, faces)
        work_v, work_f, decimated = base_v, base_f, False
        if len(base_v) > self.max_vertices:
            with _timed(timings if timings is not None else {}, "decimate"):
                work_v, work_f = decimate_staged(base_v, base_f, self.max_vertices)
            decimated = True
        stats = _mesh_stats(verts, faces, norm, up, work_v, work_f, base_v, base_f)
        return PreparedMesh(verts, faces, norm, net, work_v, work_f, decimated, stats, source,
                            base_v, base_f, base_index, look=look, unit_meters=unit)

    def voxelise(self, prep: PreparedMesh) -> SDFStage:
        """Stage 2: SDF of the working mesh on the cubic grid."""
        return self._reused(prep, "sdf", self._voxelise, prep)

    def _reused(self, prep: PreparedMesh, name: str, fn, *args):
        """``fn(*args)``, kept for the next run while ``prep`` is the remembered mesh (``reuse_mesh``)."""
        memo = self._mesh_memo
        if memo is None or memo["prep"] is not prep:
            return fn(*args)
        if name not in memo:
            memo[name] = fn(*args)
        return memo[name]

    def _voxelise(self, prep: PreparedMesh) -> SDFStage:
        from autorig.geometry.voxel import compute_sdf

        sdf = compute_sdf(prep.work_verts, prep.work_faces, resolution=self.resolution)
        inside = int((np.asarray(sdf.values) < 0).sum())
        if inside < MIN_INSIDE_VOXELS:
            raise TooThinError(f"{prep.source}: the mesh is too thin to voxelise ({inside} voxels inside at "
                               f"resolution {self.resolution}); autorig needs a body with volume")
        return SDFStage(sdf, inside)

    def joints(self, sdf: SDFStage, pool=None, given: np.ndarray | None = None) -> Joints:
        """Stage 3: JointNet (``pool``: an executor for the mirrored test-time views, see ``overlap``).

        ``given``: (22, 3) network-frame joints fixed by hand, NaN rows for the others
        (:meth:`given_joints`): kept exactly, the others decoded around them."""
        if given is not None:
            return self.given_joints(sdf, given, pool)
        readout = None
        if isinstance(self.models, Models):
            pos, conf, readout = self.models.predict_joints(sdf.sdf, pool=pool, views=True)
        else:
            pos, conf = self.models.predict_joints(sdf.sdf)
        return Joints(np.asarray(pos, dtype=np.float64), np.asarray(conf, dtype=np.float64), readout=readout)

    def given_joints(self, sdf: SDFStage, given: np.ndarray, pool=None) -> Joints:
        """Stage 3 with joints given by hand: all 22 given skip JointNet; some given run it and
        decode the rest consistently with them (:mod:`autorig.models.given_decode`)."""
        from autorig.models.given_decode import given_mask

        given = np.asarray(given, dtype=np.float64).reshape(-1, 3)
        fixed = given_mask(given)
        if fixed.all():
            return Joints(given.copy(), np.ones(len(given)), given=fixed)
        if isinstance(self.models, Models):
            pos, conf, auto = self.models.predict_joints_given(sdf.sdf, given, pool=pool)
        else:  # a stand-in without heatmaps: its joints, the given ones put in place
            auto, conf = self.models.predict_joints(sdf.sdf)
            auto = np.asarray(auto, dtype=np.float64)
            pos = np.where(fixed[:, None], given, auto)
        conf = np.where(fixed, 1.0, np.asarray(conf, dtype=np.float64))
        return Joints(np.asarray(pos, dtype=np.float64), conf, given=fixed, automatic=np.asarray(auto))

    def rotations(self, prep: PreparedMesh, sdf: SDFStage, joints: Joints) -> Rotations:
        """Stage 4: RotNet."""
        R = self.models.predict_rotations(joints.positions, prep=prep, sdf=sdf.sdf)
        return Rotations(np.asarray(R, dtype=np.float64))

    def bind(self, joints: Joints, rots: Rotations) -> BindSkeleton:
        """Stage 5: the bind skeleton whose bones, turned by the rotations, give the posed joints."""
        from autorig.geometry.kinematics import bind_joints_from_pose

        b = bind_joints_from_pose(joints.positions, rots.global_rot, list(PARENTS))
        return BindSkeleton(np.asarray(b, dtype=np.float64), joints.positions.copy())

    def features(self, prep: PreparedMesh, sdf: SDFStage, joints: Joints, readout=None) -> BoneDistances:
        """Stage 6: volumetric geodesic bone distances from the predicted joints.

        ``readout``: :func:`autorig.geometry.geodesic.volume_readout` of the working mesh
        and SDF, when already computed (it does not depend on the joints)."""
        from autorig.geometry.geodesic import bone_distances

        d = bone_distances(prep.work_verts, sdf.sdf, joints.positions, readout=readout)
        return BoneDistances(np.asarray(d, dtype=np.float32))

    def skin(self, prep: PreparedMesh, feats: BoneDistances, joints: Joints, tables=None) -> Weights:
        """Stage 7: SkinNet on the working mesh, filtered (``full`` is filled by :meth:`transfer`).

        ``tables``: :func:`skinnet_tables` of the working mesh, when already computed."""
        from autorig.geometry.kinematics import filter_weights

        kw = {"tables": tables} if tables is not None and isinstance(self.models, Models) else {}
        raw = np.asarray(self.models.predict_weights(prep.work_verts, prep.work_faces, feats.values,
                                                     joints=joints.positions, **kw), dtype=np.float64)
        work = filter_weights(raw)
        return Weights(raw, work, work[prep.base_index] if not prep.decimated else None)

    def transfer(self, prep: PreparedMesh, weights: Weights, geometry=None) -> Weights:
        """Stage 7b: carry the working-mesh weights to every original vertex.

        ``geometry``: :func:`transfer_geometry` of the working mesh at the base vertices,
        when already computed (it does not depend on the weights)."""
        from autorig.geometry.kinematics import filter_weights

        work = weights.work
        if prep.decimated:
            corners, bary = geometry if geometry is not None else transfer_geometry(
                prep.work_verts, prep.work_faces, prep.base_verts)
            base = apply_transfer(corners, bary, work)
            # Barycentric blends of filtered rows can hold up to 9 influences; filter again
            # so every vertex obeys the same 3-influence rule the exporters assume.
            base = filter_weights(np.clip(base, 0.0, None))
        else:
            base = work
        return Weights(weights.raw, work, base[prep.base_index])

    def unpose(self, prep: PreparedMesh, skel: BindSkeleton, rots: Rotations, weights: Weights) -> Unposed:
        """Stage 8: exact inverse LBS of the full mesh, then feet to the ground."""
        verts, w, n_sing = _safe_inverse_lbs(prep.net_verts, weights.full, rots.global_rot, skel.posed_joints,
                                             skel.bind_joints)
        feet = [JOINT_INDEX[n] for n in ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")]
        on_feet = np.isin(w.argmax(1), feet)
        ground = float(verts[on_feet, 1].min()) if on_feet.any() else float(verts[:, 1].min())
        shift = np.array([0.0, -ground, 0.0])
        return Unposed(verts + shift, skel.bind_joints + shift, w, -ground, n_sing)

    @property
    def selfcheck_rules(self):
        """The verdict's rules (:func:`autorig.selfcheck.verdict.load_rules`; the shipped ones by default)."""
        if self._rules is None or isinstance(self._rules, (str, Path)):
            from autorig.selfcheck.verdict import load_rules

            self._rules = load_rules(self._rules)
        return self._rules

    def check(self, prep: PreparedMesh, sdf: SDFStage, joints: Joints, rots: Rotations, skel: BindSkeleton,
              weights: Weights, unposed: Unposed):
        """Stage 8b: the self-check (:mod:`autorig.selfcheck.stage`): checks and verdict, the weight
        repair of a torn unposed mesh, and the second try of a rig that is not ``good``.

        Returns ``(attempt, SelfCheck)``: the stage outputs of the rig to hand over (the first
        rig unless a repair or a candidate scored higher) and the record of what was tried."""
        from autorig.selfcheck.stage import Attempt, SelfCheckStage

        readout = joints.readout
        stage = SelfCheckStage(self, prep, sdf, self.selfcheck_rules,
                               None if readout is None else readout.peaks(),
                               2.0 * float(sdf.sdf.spec.voxel_size) if readout is None else readout.heatmap_voxel)
        return stage.run(Attempt("first", joints, rots, skel, weights, unposed))

    def finish(self, prep: PreparedMesh, joints: Joints, rots: Rotations, skel: BindSkeleton, unposed: Unposed,
               sdf: SDFStage, timings: dict, warnings: list[str], selfcheck=None) -> RigResult:
        """Stage 9: map everything to the output frame (file units, Y up)."""
        norm = prep.normalization

        def out(x):  # network -> output frame (R_up @ file)
            return np.asarray(x, dtype=np.float64) / norm.scale + norm.offset

        warnings = list(warnings) + list(getattr(prep.look, "warnings", None) or []) + \
            _skeleton_warnings(sdf, joints, skel)
        if unposed.singular_vertices:
            warnings.append(f"{unposed.singular_vertices} vertices had a singular weight blend and were bound to "
                            "their dominant joint only")
        if selfcheck is not None:
            warnings += selfcheck_warnings(selfcheck)
        return RigResult(
            input_verts=prep.file_verts @ norm.rotation.T,
            faces=prep.faces,
            posed_joints=out(skel.posed_joints),
            global_rot=rots.global_rot,
            bind_joints=out(unposed.bind_joints),
            weights=unposed.weights,
            unposed_verts=out(unposed.verts),
            normalization=norm,
            stats=prep.stats,
            warnings=warnings,
            timings=timings,
            source=prep.source,
            weights_source=str(getattr(self.models, "source", "")),
            confidence=joints.confidence if selfcheck is None else np.asarray(selfcheck.checks.confidence),
            look=prep.look,
            given_joints=tuple(JOINT_NAMES[j] for j in np.flatnonzero(joints.given)) if joints.given is not None
            else (),
            automatic_joints=None if joints.automatic is None else out(joints.automatic),
            unit_meters=prep.unit_meters,
            selfcheck=selfcheck,
        )

    def _helper(self):
        """The one helper thread of ``overlap`` (made once per pipeline)."""
        if getattr(self, "_pool", None) is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="autorig-overlap")
        return self._pool

    # ------------------------------------------------------------------ all of it

    def run(self, mesh_or_path, up_axis: str | None = None, given_joints=None) -> RigResult:
        """Rig one mesh (a path, an :class:`autorig.io.mesh.Mesh`, a trimesh, or ``(verts, faces)``).

        ``given_joints``: :class:`autorig.io.joints_file.GivenJoints` (input file coordinates)
        to keep exactly; refused with a ``JointsFileError`` when far outside the mesh."""
        t: dict[str, float] = {}
        with _timed(t, "load"):
            prep = self.load(mesh_or_path, up_axis, timings=t)
        given = None
        if given_joints is not None:
            from autorig.io.joints_file import check_inside

            check_inside(given_joints, prep.file_verts)
            given = prep.normalization.apply(given_joints.array())
        if "decimate" in t:  # reported on its own, not twice
            t["load"] -= t["decimate"]
        warnings = _mesh_warnings(prep.stats, self.max_vertices)
        with _timed(t, "models"):
            _ = self.models
        pool = self._helper() if self.overlap and isinstance(self.models, Models) else None
        tables = transfer = None
        if pool is not None and prep.decimated and "trimesh" not in sys.modules:
            # The transfer's R-tree comes with trimesh, which the OBJ reader no longer imports.
            # Importing it (~0.5 s, a fresh process only) on the helper would hold the GIL
            # against the SDF and queue JointNet's mirrored views behind it; here it costs
            # what it did inside the reader.
            with _timed(t, "load"):
                import trimesh  # noqa: F401
        if pool is not None:
            # Neither depends on the networks: the second thread does them during the SDF.
            tables = pool.submit(self._reused, prep, "tables", skinnet_tables, prep.work_verts, prep.work_faces,
                                 int(self.models.skinnet.hparams.get("knn", 8)))
            if prep.decimated:
                transfer = pool.submit(self._reused, prep, "transfer", transfer_geometry, prep.work_verts,
                                       prep.work_faces, prep.base_verts)
        with _timed(t, "sdf"):
            sdf = self.voxelise(prep)
        readout = None
        if pool is not None:
            from autorig.geometry.geodesic import volume_readout

            # The geodesics' joint-independent half, on the helper while JointNet runs (queued
            # before JointNet's mirrored views: measured 0.12 -> 0.08 s off the geodesic
            # stage for ~0.02 s more JointNet on the 8K reference).
            readout = pool.submit(self._reused, prep, "readout", volume_readout, prep.work_verts, sdf.sdf)
        with _timed(t, "jointnet"):
            joints = self.joints(sdf, pool=pool, given=given)
        if given_joints is not None and joints.automatic is None and given_joints.automatic is not None:
            joints.automatic = prep.normalization.apply(given_joints.automatic)
        with _timed(t, "rotnet"):
            rots = self.rotations(prep, sdf, joints)
        with _timed(t, "bind"):
            skel = self.bind(joints, rots)
        with _timed(t, "geodesic"):
            feats = self.features(prep, sdf, joints, readout=readout.result() if readout is not None else None)
        with _timed(t, "skinnet"):
            weights = self.skin(prep, feats, joints, tables=tables.result() if tables is not None else None)
        if prep.decimated:
            with _timed(t, "transfer"):
                weights = self.transfer(prep, weights, geometry=transfer.result() if transfer is not None else None)
        with _timed(t, "unpose"):
            unposed = self.unpose(prep, skel, rots, weights)
        check = None
        if self.self_check:
            with _timed(t, "selfcheck"):
                att, check = self.check(prep, sdf, joints, rots, skel, weights, unposed)
            joints, rots, skel, unposed = att.joints, att.rots, att.skel, att.unposed
        with _timed(t, "finish"):
            result = self.finish(prep, joints, rots, skel, unposed, sdf, t, warnings, selfcheck=check)
        t["total"] = float(sum(v for k, v in t.items() if k != "total"))
        return result


# ----------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------


def _read_input(mesh_or_path):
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
        raise UnreadableInputError(f"{name}: cannot read the file ({type(e).__name__}: {_short(e)})") from None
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


def _short(e: BaseException, n: int = 160) -> str:
    s = " ".join(str(e).split()) or type(e).__name__
    return s if len(s) <= n else s[: n - 3] + "..."


def _classify_load_error(path: Path, e: InputError) -> MeshInputError:
    """Map a loader's InputError onto an exit-code error by what it says."""
    msg = _short(e, 300)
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


def decimate_staged(verts: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`autorig.geometry.mesh_ops.decimate` in steps of at most ~8x.

    In one large step fast-simplification can stall far above the target (seen on a
    350K-vertex subdivided mesh: it stops near 17.6K whatever the target, and every
    retry restarts from the full mesh); from an intermediate result it carries on.
    Where a step still cannot reach its target, the bound is relaxed (doubled, up to
    8x) rather than failing: the networks then see somewhat more vertices than asked
    (the caller reports it).
    """
    from autorig.geometry.mesh_ops import decimate

    v, f = np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    targets = [int(target)]
    while len(v) / targets[-1] > 8:
        targets.append(targets[-1] * 4)
    for t in reversed(targets):
        bound = t
        while len(v) > bound:
            try:
                v, f = decimate(v, f, bound)
            except RuntimeError:
                if bound >= 8 * t:
                    raise
                bound *= 2
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def _mesh_stats(verts, faces, norm, up, work_v, work_f, base_v=None, base_f=None) -> MeshStats:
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


def _mesh_warnings(s: MeshStats, max_vertices: int | None = None) -> list[str]:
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


def _skeleton_warnings(sdf: SDFStage, joints: Joints, skel: BindSkeleton) -> list[str]:
    w = []
    from autorig.selfcheck.checks import bone_length_ratios, joints_outside

    # A voxel of slack: the sampled SDF at the centre of a limb thinner than a voxel is
    # positive even though the joint is inside.
    tol = OUTSIDE_TOLERANCE + float(sdf.sdf.spec.voxel_size)
    outside = [JOINT_NAMES[j] for j in joints_outside(sdf.sdf.sample(joints.positions), tol)]
    if outside:
        w.append(f"{len(outside)} predicted joints lie outside the volume ({', '.join(outside)}); "
                 "the mesh may not be a biped")
    bad = [f"{JOINT_NAMES[left][4:]} {r:.1f}x" for left, r in bone_length_ratios(skel.bind_joints, 0.02).items()
           if r > ASYMMETRY_RATIO]
    if bad:
        w.append(f"the skeleton is very asymmetric (left/right bone length ratio: {', '.join(bad)}); "
                 "the mesh may not be a biped")
    return w


def selfcheck_warnings(check) -> list[str]:
    """What the self-check (:class:`autorig.selfcheck.stage.SelfCheck`) tells the user, one line each."""
    w = []
    first = check.first_verdict
    if check.chosen != "first" or any(a.get("repaired_vertices") for a in check.attempts[:1]):
        fixed = [a for a in check.attempts if a["name"] == check.chosen][0]
        how = f"the second try's {check.chosen!r} rig" if check.chosen != "first" else "the rig"
        rep_n = f" after re-solving the weights of {fixed['repaired_vertices']} torn vertices" \
            if fixed["repaired_vertices"] else ""
        w.append(f"self-check: the first rig was {first.verdict} (score {first.score:.2f}); kept {how}{rep_n}, "
                 f"{check.verdict.verdict} (score {check.verdict.score:.2f})")
    if check.verdict.verdict != "good":
        w.append(f"self-check: the rig is {check.verdict.verdict} (score {check.verdict.score:.2f}): "
                 f"{', '.join(check.verdict.reasons)}; open it before using it")
    return w


def _safe_inverse_lbs(verts, weights, global_rot, posed, bind):
    """Exact inverse LBS; vertices whose blended matrix is (near) singular are bound to
    their dominant joint alone (rigid, always invertible), and their weights changed to
    match so skinning the result reproduces the input exactly."""
    from autorig.geometry.kinematics import blend_matrices, inverse_lbs, lbs_matrices

    M = lbs_matrices(global_rot, posed, bind)
    w = np.asarray(weights, dtype=np.float64).copy()
    A = blend_matrices(w, M)[:, :, :3]
    det = np.linalg.det(A)
    bad = ~(np.abs(det) > SINGULAR_DET)
    if bad.any():
        onehot = np.zeros_like(w[bad])
        onehot[np.arange(int(bad.sum())), w[bad].argmax(1)] = 1.0
        w[bad] = onehot
    out = inverse_lbs(np.asarray(verts, dtype=np.float64), w, M)
    return np.asarray(out), w, int(bad.sum())


# ----------------------------------------------------------------------------------
# Model loading
# ----------------------------------------------------------------------------------


def _load_models(weights, device):
    """The three networks behind one small interface (see :class:`Models`)."""
    return Models.load(weights, device)


CHECKPOINT_NAMES = {"jointnet": "jointnet.pt", "rotnet": "rotnet.pt", "skinnet": "skinnet.pt"}
#: loaded when the folder has it: FacingNet, whose facing the joint decoder names the sides by
OPTIONAL_CHECKPOINT_NAMES = {"facingnet": "facingnet.pt"}


class Models:
    """JointNet, RotNet and SkinNet in eval mode, with the pre- and post-processing
    each was trained with (:mod:`autorig.models`).

    Build with :meth:`load` from a checkpoint folder, or directly from modules.
    """

    def __init__(self, jointnet, rotnet, skinnet, device: str = "cpu", source: str = "", facingnet=None):
        self.jointnet, self.rotnet, self.skinnet, self.facingnet = jointnet, rotnet, skinnet, facingnet
        self.device = device
        self.source = source
        for m in (jointnet, rotnet, skinnet, facingnet):
            if m is not None:
                m.eval()

    @property
    def resolution(self) -> int:
        return int(self.jointnet.hparams["resolution"])

    @classmethod
    def load(cls, weights, device: str = "cpu") -> "Models":
        import torch

        from autorig.models import load_model

        try:
            torch.device(device)
        except (RuntimeError, TypeError) as e:
            raise InputError(f"unknown torch device {device!r}: {_short(e)}") from None
        if str(device).startswith("cuda") and not torch.cuda.is_available():
            raise InputError(f"device {device!r} requested but CUDA is not available here")
        if weights is None:
            weights, source = _default_weights()
        else:
            source = str(weights)
        if all(hasattr(weights, n) for n in CHECKPOINT_NAMES):  # already-built networks
            return cls(weights.jointnet, weights.rotnet, weights.skinnet, device, source,
                       getattr(weights, "facingnet", None))
        if isinstance(weights, dict):
            states = weights
        else:
            folder = Path(weights)
            if not folder.is_dir():
                raise InputError(f"--weights {folder}: not a folder (expected jointnet.pt, rotnet.pt, skinnet.pt)")
            missing = [n for n in CHECKPOINT_NAMES.values() if not (folder / n).is_file()]
            if missing:
                raise InputError(f"--weights {folder}: missing {', '.join(missing)}")
            states = {k: folder / n for k, n in CHECKPOINT_NAMES.items()}
            states.update({k: folder / n for k, n in OPTIONAL_CHECKPOINT_NAMES.items() if (folder / n).is_file()})
        nets = {}
        for net in [*CHECKPOINT_NAMES, *(k for k in OPTIONAL_CHECKPOINT_NAMES if k in states)]:
            try:
                nets[net] = load_model(states[net], net, map_location=device)
            except InputError:
                raise
            except (OSError, RuntimeError, KeyError, ValueError, EOFError) as e:
                raise InputError(f"cannot load the {net} checkpoint {states[net]}: {_short(e)}") from None
        return cls(nets["jointnet"], nets["rotnet"], nets["skinnet"], device, source, nets.get("facingnet"))

    def predict_joints(self, sdf, pool=None, views: bool = False):
        """SDFGrid -> posed joints (22, 3) in its frame, and the peak heatmap probability (22,).

        ``pool``: an executor that runs the mirrored half of the test-time views (same result).
        ``views``: also return a :class:`ViewReadout` (each test-time view's peaks, and decodes
        of other views for the self-check's second try), or None when the network is not read
        through the eight test-time views."""
        pos, conf, (_, vals, origin, vs, R, dec, facing, halves) = self._joints_and_heatmaps(sdf, pool)
        if not views:
            return pos, conf
        return pos, conf, None if halves is None else ViewReadout(halves, vals, origin[None], vs, R, dec, facing)

    def predict_joints_given(self, sdf, given: np.ndarray, pool=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`predict_joints` with joints fixed by hand: ``given`` (22, 3) in the SDF's
        frame, NaN rows for the others. Returns (joints, confidence, the automatic joints)."""
        from autorig.models.given_decode import decode_with_given

        auto, conf, (logits, vals, origin, vs, R, dec, _, _) = self._joints_and_heatmaps(sdf, pool)
        pos = decode_with_given(logits, vals, origin, vs, R, dec, auto, given)
        return pos, conf, auto

    def _joints_and_heatmaps(self, sdf, pool=None):
        """(joints (22, 3), confidence (22,), (logits, SDF tensor, origin, voxel size, R, decode config,
        facing, the two halves of the test-time views' logits (:func:`tta_halves`) or None))."""
        import torch

        from autorig.models.joint_decode import decode_joints
        from autorig.models.jointnet import read_logits, sdf_to_input, tta_combine

        hp = self.jointnet.hparams
        vs = float(sdf.spec.voxel_size)
        R = int(sdf.spec.resolution)
        if R != int(hp["resolution"]):
            raise InputError(f"the SDF grid is {R}^3 but this JointNet was trained at {hp['resolution']}^3")
        vals = torch.as_tensor(np.asarray(sdf.values, dtype=np.float32), device=self.device)[None]
        x = sdf_to_input(vals, torch.tensor([vs]), float(hp.get("clip_voxels", 8.0)))[:, None]
        dec = getattr(self.jointnet, "decode", None) or {}   # how this network's heatmaps are read
        facing = halves = None
        with torch.inference_mode():
            if dec.get("canonical"):
                # labelled sides: read in the quarter turn that faces the body +Z (FacingNet's facing)
                facing = self.predict_facing(vals, vs)
                if facing is None:
                    raise InputError("this JointNet reads the body turned to face +Z and needs facingnet.pt "
                                     "beside jointnet.pt")
                logits = read_logits(self.jointnet, x, dec, facing)
            elif dec.get("tta"):
                halves = tta_halves(self.jointnet, x, pool)
                logits = tta_combine(*halves)
            else:
                logits = read_logits(self.jointnet, x, dec)
            conf = torch.sigmoid(logits.float().flatten(2).max(-1).values)[0]
            if facing is None and (dec.get("w_facenet") or dec.get("w_side")):
                facing = self.predict_facing(vals, vs)
        origin = np.asarray(sdf.spec.origin, dtype=np.float64)
        pos = decode_joints(logits, vals, origin[None], np.array([vs]), R, dec, facing=facing)[0]
        return pos, conf.cpu().numpy(), (logits, vals, origin, vs, R, dec, facing, halves)

    def predict_facing(self, vals, vs: float):
        """(1, R, R, R) SDF tensor -> (1, 3) FacingNet forward direction, or None without a FacingNet."""
        if self.facingnet is None:
            return None
        from autorig.models.facingnet import facing_from_sdf

        try:
            return facing_from_sdf(self.facingnet, vals, vs)
        except ValueError as e:
            raise InputError(str(e)) from None

    def predict_rotations(self, joints: np.ndarray, **_) -> np.ndarray:
        """Posed joints (22, 3) -> global rotations (22, 3, 3), averaged over the symmetry
        views the checkpoint asks for (``config.predict``; none: one view)."""
        from autorig.models.rotnet import rotations_over_views

        views = getattr(self.rotnet, "predict", None) or {}
        # float64 and projected onto SO(3), so the LBS and exported quaternions are exact rotations
        return rotations_over_views(self.rotnet, joints, int(views.get("yaw_views", 1)),
                                    bool(views.get("mirror", False)))

    def predict_weights(self, verts: np.ndarray, faces: np.ndarray, bone_dist: np.ndarray,
                        joints: np.ndarray, tables=None) -> np.ndarray:
        """Working mesh (W, 3)/(G, 3), bone distances (W, 26), joints (22, 3) -> weights (W, 22).

        ``tables``: :func:`skinnet_tables` of the mesh, when already computed."""
        import torch

        from autorig.models.skinnet import collate_graphs

        hp = self.skinnet.hparams
        g = collate_graphs([skinnet_item(verts, faces, bone_dist, joints, int(hp.get("knn", 8)),
                                         float(hp.get("tau", 0.02)), tables=tables)])["graph"].to(self.device)
        with torch.inference_mode():
            logp = self.skinnet(g)
        return logp.double().exp().cpu().numpy()


def skinnet_item(verts, faces, bone_dist, joints, knn: int, tau: float, tables=None) -> dict:
    """One mesh's SkinNet input, built exactly as :class:`autorig.train.datasets.SkinNetDataset` builds it.

    ``tables``: ``skinnet_tables(verts, faces, knn)``, when already computed."""
    from autorig.models.skinnet import vertex_features

    verts = np.asarray(verts, dtype=np.float64)
    mesh_nbr, knn_nbr = tables if tables is not None else skinnet_tables(verts, faces, knn)
    return {"x": vertex_features(verts, bone_dist, joints, tau), "mesh_nbr": mesh_nbr, "knn_nbr": knn_nbr}


def skinnet_tables(verts, faces, knn: int) -> tuple[np.ndarray, np.ndarray]:
    """SkinNet's neighbour tables of a mesh (they depend on the mesh alone, not on the joints).

    Returns ``(mesh_nbr (V, D), knn_nbr (V, knn + 1))`` as :func:`skinnet_item` uses them."""
    from autorig.geometry.mesh_ops import mesh_edges
    from autorig.models.skinnet import knn_neighbours, mesh_neighbours

    verts = np.asarray(verts, dtype=np.float64)
    return mesh_neighbours(np.asarray(mesh_edges(faces)), len(verts)), knn_neighbours(verts, knn)


def transfer_geometry(src_verts, src_faces, dst_points) -> tuple[np.ndarray, np.ndarray]:
    """The weights-independent half of :func:`autorig.geometry.mesh_ops.transfer_weights`.

    Args:
        src_verts: (V, 3); src_faces: (F, 3); dst_points: (N, 3).
    Returns:
        corners (N, 3) int64: the source triangle nearest each point, and bary (N, 3):
        the barycentrics of the closest point on it, clipped and renormalised exactly as
        ``transfer_weights`` does, so ``apply_transfer(corners, bary, W)`` equals
        ``transfer_weights(src_verts, src_faces, W, dst_points)``.
    """
    import trimesh

    from autorig.geometry.mesh_ops import closest_surface_points

    src_verts = np.asarray(src_verts, dtype=np.float64)
    src_faces = np.asarray(src_faces, dtype=np.int64)
    dst_points = np.asarray(dst_points, dtype=np.float64).reshape(-1, 3)
    if len(dst_points) == 0:
        return np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3))
    closest, tri = closest_surface_points(src_verts, src_faces, dst_points)
    corners = src_faces[tri]
    bary = trimesh.triangles.points_to_barycentric(src_verts[corners], closest)
    bary = np.clip(np.nan_to_num(bary, nan=1.0 / 3.0), 0.0, None)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-12)
    return corners, bary


def apply_transfer(corners: np.ndarray, bary: np.ndarray, src_weights: np.ndarray) -> np.ndarray:
    """(N, J) weights at the points of :func:`transfer_geometry` from source weights (V, J)."""
    src_weights = np.asarray(src_weights, dtype=np.float64)
    if len(corners) == 0:
        return np.zeros((0, src_weights.shape[1]))
    return np.einsum("nc,ncj->nj", bary, src_weights[corners])


def tta_halves(model, x, pool=None):
    """The two halves of :func:`autorig.models.jointnet.tta_logits`'s eight views: the last-stack
    logits (4B, 22, r, r, r) of ``tta_views(x, False)`` and ``tta_views(x, True)``, the mirrored
    half on ``pool``'s thread when given.

    The halves are the same forward passes as there, and ``tta_combine`` sums the eight views in
    the same order, so ``tta_combine(*tta_halves(...))`` is bit-identical to ``tta_logits``
    (tests/test_pipeline_overlap.py checks it); with one torch thread per caller, the halves
    then run on two cores.
    """
    import torch

    from autorig.models.jointnet import tta_views

    def half(mirror: bool):
        # inference_mode is per thread: the caller's does not reach the pool's thread.
        with torch.inference_mode():
            return model(tta_views(x, mirror))[-1].float()

    if pool is None:
        return half(False), half(True)
    mirrored = pool.submit(half, True)
    return half(False), mirrored.result()


def tta_logits_overlapped(model, x, pool):
    """:func:`autorig.models.jointnet.tta_logits` with its mirrored half on ``pool``'s thread
    (:func:`tta_halves`)."""
    from autorig.models.jointnet import tta_combine

    return tta_combine(*tta_halves(model, x, pool))


class ViewReadout:
    """What JointNet's test-time views say one by one, for the self-check.

    Built from the two halves of the views' logits (:func:`tta_halves`) and what the decoder
    needs; :meth:`peaks` is cheap (one argmax per view and heatmap), :meth:`alternatives`
    runs the decoder twice and is called only by the second try.
    """

    def __init__(self, halves, vals, origin, voxel_size: float, resolution: int, decode_cfg: dict, facing):
        self.halves, self.vals, self.origin = halves, vals, origin
        self.voxel_size, self.resolution, self.decode_cfg, self.facing = float(voxel_size), int(resolution), \
            decode_cfg, facing

    @property
    def heatmap_voxel(self) -> float:
        """Heatmap voxel size, network units (two input voxels)."""
        return 2.0 * self.voxel_size

    def peaks(self) -> np.ndarray:
        """(8, 22, 3) each view's own per-heatmap peak (occupied voxels only), network frame."""
        import torch

        from autorig.models.jointnet import decode_heatmaps, heatmap_to_world, occupancy_mask, tta_aligned_views

        vs = np.array([self.voxel_size])
        with torch.inference_mode():
            mask = occupancy_mask(self.vals, torch.as_tensor(vs, dtype=self.vals.dtype),
                                  float(self.decode_cfg.get("margin_voxels", 1.0)))
            idx = [decode_heatmaps(v, mask).cpu().numpy() for v in tta_aligned_views(*self.halves)]
        return np.concatenate([heatmap_to_world(i, self.origin, vs, self.resolution) for i in idx])

    def alternatives(self) -> list[tuple[str, np.ndarray]]:
        """The joints (22, 3) decoded from each half of the views alone: ``("views_plain", ...)``
        (the four quarter turns) and ``("views_mirrored", ...)``."""
        import torch

        from autorig.models.joint_decode import decode_joints
        from autorig.models.jointnet import tta_aligned_views

        with torch.inference_mode():
            v = tta_aligned_views(*self.halves)
            means = {"views_plain": sum(v[:4]) / 4.0, "views_mirrored": sum(v[4:]) / 4.0}
        return [(name, decode_joints(lg, self.vals, self.origin, np.array([self.voxel_size]), self.resolution,
                                     self.decode_cfg, facing=self.facing)[0]) for name, lg in means.items()]


def _default_weights():
    """The shipped checkpoints, via ``autorig.weights.load_default_weights``."""
    try:
        from autorig.weights import load_default_weights
    except ImportError:
        load_default_weights = None
    if load_default_weights is None:
        raise InputError("this autorig install has no shipped weights yet; pass --weights DIR with "
                         "jointnet.pt, rotnet.pt and skinnet.pt")
    return load_default_weights(), "shipped"
