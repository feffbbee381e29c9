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

This module is the orchestration only; what it puts together lives by concern (docs/DESIGN.md):
the stage dataclasses in :mod:`autorig.stages`, the input's reading and checks in
:mod:`autorig.io.validate`, the errors and exit codes in :mod:`autorig.errors`, the networks
behind :class:`Models` in :mod:`autorig.models.loader`, the geometry in :mod:`autorig.geometry`,
the self-check and its warnings in :mod:`autorig.selfcheck.stage`. The names a caller of the
pipeline meets (the stage types, :class:`RigResult`, :class:`Models`, the errors) can be
imported from here too.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from autorig.errors import (  # noqa: F401 - the input errors and exit codes are part of the pipeline's interface
    EXIT_CODES, DegenerateMeshError, InputError, MeshInputError, NoMeshError, NonFiniteError, PointCloudError,
    TooThinError, UnreadableInputError,
)
from autorig.geometry.mesh_ops import apply_transfer, decimate_staged, transfer_geometry, weld
from autorig.io.validate import (  # noqa: F401 - SUPPORTED_EXTENSIONS and validate_mesh are part of the interface
    SUPPORTED_EXTENSIONS,
    check_thickness,
    mesh_stats,
    mesh_warnings,
    read_input,
    validate_mesh,
)
from autorig.models.loader import Models
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS
from autorig.stages import (  # noqa: F401 - the stage types are part of the pipeline's interface
    OUTSIDE_TOLERANCE, BindSkeleton, BoneDistances, Joints, MeshStats, PreparedMesh, RigResult, Rotations, SDFStage,
    Unposed, Weights,
)


#: A vertex whose blended skinning matrix has |det| below this is bound rigidly to its
#: dominant joint: blends of rotations far apart shrink space (two joints 50/50 and
#: 145 degrees apart give det ~ 0.1), and inverting them throws vertices far out.
SINGULAR_DET = 0.1
#: Minimum number of inside voxels for a mesh to count as having a volume.
MIN_INSIDE_VOXELS = 8


def _timed(timings: dict, name: str):
    class _T:
        def __enter__(self):
            self.t = time.perf_counter()

        def __exit__(self, *exc):
            timings[name] = timings.get(name, 0.0) + time.perf_counter() - self.t
            return False

    return _T()


class Pipeline:
    """Rig posed meshes.

    Args:
        weights: None for the shipped weights (``autorig.weights.load_default_weights``),
            a folder with ``jointnet.pt``, ``rotnet.pt`` and ``skinnet.pt`` (and, used when
            present, ``facingnet.pt``, ``refinenet.pt`` and ``frontnet.pt``), or a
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
                 second_try: bool = True, second_try_candidates=None, selfcheck_rules=None):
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
                self._models = Models.load(self.weights, self.device)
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
        verts, faces, file_up, source, look, unit = read_input(mesh_or_path)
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
        check_thickness(net, faces, source)
        # Formats like STL store a triangle soup: weld coincident vertices so the networks
        # see one connected surface (results map back through base_index).
        base_v, base_f, base_index = weld(net, faces)
        work_v, work_f, decimated = base_v, base_f, False
        if len(base_v) > self.max_vertices:
            with _timed(timings if timings is not None else {}, "decimate"):
                work_v, work_f = decimate_staged(base_v, base_f, self.max_vertices)
            decimated = True
        stats = mesh_stats(verts, faces, norm, up, work_v, work_f, base_v, base_f)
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

        ``tables``: :func:`autorig.models.skinnet.skinnet_tables` of the working mesh, when already computed."""
        from autorig.geometry.kinematics import filter_weights

        kw = {"tables": tables} if tables is not None and isinstance(self.models, Models) else {}
        raw = np.asarray(self.models.predict_weights(prep.work_verts, prep.work_faces, feats.values,
                                                     joints=joints.positions, **kw), dtype=np.float64)
        work = filter_weights(raw)
        return Weights(raw, work, work[prep.base_index] if not prep.decimated else None)

    def transfer(self, prep: PreparedMesh, weights: Weights, geometry=None) -> Weights:
        """Stage 7b: carry the working-mesh weights to every original vertex.

        ``geometry``: :func:`autorig.geometry.mesh_ops.transfer_geometry` of the working mesh at the base vertices,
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

        stage = SelfCheckStage.for_joints(self, prep, sdf, self.selfcheck_rules, joints)
        return stage.run(Attempt("first", joints, rots, skel, weights, unposed))

    def finish(self, prep: PreparedMesh, joints: Joints, rots: Rotations, skel: BindSkeleton, unposed: Unposed,
               sdf: SDFStage, timings: dict, warnings: list[str], selfcheck=None) -> RigResult:
        """Stage 9: map everything to the output frame (file units, Y up)."""
        from autorig.selfcheck.stage import selfcheck_warnings, skeleton_warnings

        norm = prep.normalization

        def out(x):  # network -> output frame (R_up @ file)
            return np.asarray(x, dtype=np.float64) / norm.scale + norm.offset

        warnings = list(warnings) + list(getattr(prep.look, "warnings", None) or []) + \
            skeleton_warnings(sdf, joints, skel)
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
        warnings = mesh_warnings(prep.stats, self.max_vertices)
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
            from autorig.models.skinnet import skinnet_tables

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
