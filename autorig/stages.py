"""The pipeline's stage outputs, from the prepared mesh to the :class:`RigResult` the
exporters write, and the constants the self-check shares with the pipeline's warnings.

In a module of their own because :mod:`autorig.pipeline` (which makes them), the input
checks (:mod:`autorig.io.validate`, which fill :class:`MeshStats`) and the self-check
(:mod:`autorig.selfcheck.stage`, which re-runs stages on them) need them, and the pipeline
imports both: every import points down. The exporters read :class:`RigResult`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autorig.skeleton import PARENTS

#: SDF at a predicted joint above this plus one voxel (network units: fraction of the
#: largest extent) means the joint lies outside the volume.
OUTSIDE_TOLERANCE = 0.02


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
class SDFStage:
    """Stage 2: the SDF of the working mesh in the network frame (``sdf``: SDFGrid)."""

    sdf: object
    inside_voxels: int


@dataclass
class Joints:
    """Stage 3: predicted posed joints (22, 3), network frame; ``confidence`` (22,) peak probability.

    ``given``: (22,) bool, the joints fixed by hand (``--joints``; kept exactly), or None;
    ``automatic``: (22, 3) the joints JointNet decoded before the given ones were applied, or None.
    """

    positions: np.ndarray
    confidence: np.ndarray
    given: np.ndarray | None = None
    automatic: np.ndarray | None = None
    #: the test-time views one by one (:class:`autorig.models.loader.ViewReadout`, for the self-check), or None
    readout: object = None


@dataclass
class Rotations:
    """Stage 4: predicted global rotations (22, 3, 3), bind -> posed."""

    global_rot: np.ndarray


@dataclass
class BindSkeleton:
    """Stage 5: the bind (T-pose) skeleton consistent with the posed joints and rotations.

    Attributes:
        bind_joints: (22, 3) network frame, before the ground shift of :class:`Unposed`.
        posed_joints: (22, 3) network frame.
    """

    bind_joints: np.ndarray
    posed_joints: np.ndarray


@dataclass
class BoneDistances:
    """Stage 6: volumetric geodesic distance (W, 26) from working-mesh vertices to each bone."""

    values: np.ndarray


@dataclass
class Weights:
    """Stage 7: skin weights.

    Attributes:
        raw: (W, 22) SkinNet probabilities on the working mesh.
        work: (W, 22) filtered working-mesh weights.
        full: (V, 22) filtered weights on every original vertex (``work`` when not decimated;
            None between :meth:`Pipeline.skin` and :meth:`Pipeline.transfer` otherwise).
    """

    raw: np.ndarray
    work: np.ndarray
    full: np.ndarray | None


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
