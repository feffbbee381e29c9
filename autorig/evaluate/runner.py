"""The evaluator behind ``scripts/evaluate.py``: test samples, methods, scores, outputs.

**Test samples.** A builder dataset folder (docs/DESIGN.md: ``DIR/test/{char}.npz``
shards; ``DIR/{split}/`` or a folder of shards directly), a folder written by
``autorig pose`` (or a folder of them; each pose is moved into its network frame), or
rigged character files (:func:`samples_from_rigged`) give one sample per pose: the
posed mesh in its network frame, the GT posed joints and global rotations, the GT skin
weights and the GT T-pose rig. The character height of a pose, in its network frame,
is ``norm_scale[p]`` (the bind frame has height 1), and every metric is divided by it.
A sample's id is ``{character}_{pose:03d}``.

**Methods** (:data:`METHODS`; each ``predict(sample) -> Prediction``):

* ``ours``: ``autorig.pipeline.Pipeline(weights).run((verts, faces), up_axis="Y")``;
* ``ours_ik``: the same JointNet joints and SkinNet weights, but rotations from the
  swing-only IK of :mod:`autorig.evaluate.ik` instead of RotNet;
* ``template_fit``: :class:`autorig.baselines.template_fit.TemplateFit`, unposed with
  the same swing IK;
* ``gt_joints``: the ground truth itself (GT joints, weights and rotations; unposed by
  exact inverse LBS) -- a sanity check: every error must be 0;
* ``true_joints``, ``true_joints_rotations``: error attribution along the method. The
  pipeline with the true posed joints given (all 22, so JointNet is not run; RotNet, SkinNet,
  the unposing and the self-check's repair as in ``ours``), then also the true rotations in
  place of RotNet's (the mesh unposed by inverse LBS with the true rotations and SkinNet's
  weights). ``ours`` -> ``true_joints`` is what JointNet's errors cost, ``true_joints`` ->
  ``true_joints_rotations`` RotNet's, and what is left SkinNet's;
* ``NAME=DIR`` externals (:class:`ExternalMethod`): predictions of other programs, one
  file per sample, found as (first match wins):

  - RigNet: ``DIR/{id}_rig.txt`` or ``DIR/{id}.txt`` (``joints``/``root``/``hier``/``skin`` lines);
  - Pinocchio: ``DIR/{id}/skeleton.out`` + ``DIR/{id}/attachment.out``, or
    ``DIR/{id}_skeleton.out`` + ``DIR/{id}_attachment.out``.

  Coordinates must be those of the exported test mesh (``--export-meshes`` writes
  ``{id}.obj`` in exactly the frame scored here). Skeletons of other topologies are
  scored with Hungarian matching; their skin weights are mapped onto the 22 joints by
  name (:func:`autorig.skeleton.match_skeleton`, or :data:`PINOCCHIO_TO_22` for
  Pinocchio's 18-joint human skeleton) when names allow, else by the Hungarian joint
  matching. Pinocchio's ``attachment.out`` holds one weight per *bone*; a bone moves with
  its parent joint, so its weight goes to the parent's target joint.
"""
from __future__ import annotations

import csv
import json
import math
import os
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from autorig import skeleton as sk
from autorig.errors import InputError
from autorig.evaluate import metrics as M

#: Pinocchio's built-in human skeleton (``HumanSkeleton`` in its skeleton.cpp), in the
#: order its ``skeleton.out`` lists joints, and the 22-joint target of each. Its
#: "shoulders" joint (the root) is the top of the spine; "shoulder" joints are the upper
#: arms; "head" is near the top of the head. Spine1, Neck and both clavicles have no
#: Pinocchio joint.
PINOCCHIO_JOINTS: tuple[str, ...] = (
    "shoulders", "back", "hips", "head",
    "lthigh", "lknee", "lankle", "lfoot",
    "rthigh", "rknee", "rankle", "rfoot",
    "lshoulder", "lelbow", "lhand",
    "rshoulder", "relbow", "rhand",
)
PINOCCHIO_TO_22: dict[str, str] = {
    "shoulders": "Spine2", "back": "Spine", "hips": "Hips", "head": "Head",
    "lthigh": "LeftUpLeg", "lknee": "LeftLeg", "lankle": "LeftFoot", "lfoot": "LeftToeBase",
    "rthigh": "RightUpLeg", "rknee": "RightLeg", "rankle": "RightFoot", "rfoot": "RightToeBase",
    "lshoulder": "LeftArm", "lelbow": "LeftForeArm", "lhand": "LeftHand",
    "rshoulder": "RightArm", "relbow": "RightForeArm", "rhand": "RightHand",
}


# --------------------------------------------------------------------------------------
# Samples
# --------------------------------------------------------------------------------------


@dataclass
class Sample:
    """One posed test mesh with its ground truth.

    Attributes:
        id, character, clip, frame: identification.
        verts: (V, 3) posed mesh (network frame); faces: (F, 3).
        joints: (22, 3) GT posed joints; rotations: (22, 3, 3) GT global rotations.
        weights: (V, 22) GT skin weights.
        rest_verts: (V, 3) GT T-pose mesh, bind frame (height 1); rest_joints: (22, 3).
        height: GT bind height in the posed mesh's units (network frame: ``norm_scale``).
        repose_rots: (K, 22, 3, 3) other GT poses of the same character (the re-pose clip).
        valid: (22,) GT joints that exist (a rig without toes has them False; such joints
            are placed on their parent for skinning and left out of the joint metrics;
            joints the dataset builder placed by a rule, shard ``joint_placed``, likewise).
        source_kind: ``anny`` (parametric bodies), ``real`` (artist-made characters) or
            ``unknown``: reports give each kind its own rows.
    """

    id: str
    character: str
    clip: str
    frame: int
    verts: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    rotations: np.ndarray
    weights: np.ndarray
    rest_verts: np.ndarray
    rest_joints: np.ndarray
    height: float
    repose_rots: np.ndarray
    valid: np.ndarray = field(default_factory=lambda: np.ones(sk.NUM_JOINTS, bool))
    source_kind: str = "unknown"


def is_tpose_input(s: "Sample") -> bool:
    """Whether a sample's input is a rest-like pose: a clip the pose sources name ``rest:...``,
    or frame 0 of a mocap clip (``bvh:...``), which is the clip's calibration T-pose."""
    return s.clip.startswith("rest:") or (s.clip.startswith("bvh:") and int(s.frame) == 0)


def sample_groups(s: "Sample") -> list[str]:
    """The report rows a sample counts in besides its method's overall row: its source kind,
    and ``T-pose`` for rest-like inputs (:func:`is_tpose_input`)."""
    return [s.source_kind] + (["T-pose"] if is_tpose_input(s) else [])


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        from autorig.data.dataset import load_shard
    except ImportError:
        load_shard = None
    if load_shard is not None:
        return dict(load_shard(path))
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def shard_files(dataset: str | Path, split: str = "test") -> list[Path]:
    """The shards of a dataset folder: ``DIR/{split}/*.npz``, else ``DIR/*.npz``."""
    d = Path(dataset)
    if not d.is_dir():
        raise InputError(f"dataset folder {d} does not exist")
    for cand in (d / split, d):
        files = sorted(cand.glob("*.npz"))
        if files:
            return files
    raise InputError(f"no .npz shards in {d / split} or {d}")


def _pose_folders(d: Path) -> list[Path]:
    """``autorig pose`` folders: ``d`` itself, or its sub-folders."""
    def is_pose(p: Path) -> bool:
        m = p / "manifest.json"
        if not m.is_file():
            return False
        try:
            return json.loads(m.read_text()).get("format") == "autorig-pose-folder"
        except (OSError, ValueError):
            return False

    if is_pose(d):
        return [d]
    return sorted(p for p in d.iterdir() if p.is_dir() and is_pose(p)) if d.is_dir() else []


def samples_from_pose_folder(folder: Path, repose_frames: int = 4, limit: int | None = None) -> Iterator[Sample]:
    """Samples of a folder written by ``autorig pose`` (bind frame, height 1), each pose
    moved into its network frame as the dataset builder does."""
    from autorig.commands.pose import read_pose_folder
    from autorig.geometry.normalize import fit_normalization

    g = read_pose_folder(folder)
    P = len(g["frames"])
    char = str(g["manifest"].get("character", {}).get("id", folder.name))
    clip = str(g["manifest"].get("motion", {}).get("clip", ""))
    valid = np.all(np.isfinite(np.asarray(g["rest_joints"], float)), axis=1)
    for p in range(P if limit is None else min(P, limit)):
        pv = np.asarray(g["posed_verts"][p], np.float64)
        norm = fit_normalization(pv, up_axis="Y")
        others = [q for q in range(P) if q != p][:repose_frames] or [p]
        yield Sample(
            id=f"{folder.name}_{p:03d}", character=char, clip=clip, frame=int(g["frames"][p]),
            verts=norm.apply(pv), faces=np.asarray(g["faces"], np.int64),
            joints=norm.apply(np.asarray(g["joints"][p], np.float64)),
            rotations=np.asarray(g["rotations"][p], np.float64), weights=np.asarray(g["weights"], np.float64),
            rest_verts=np.asarray(g["rest_verts"], np.float64), rest_joints=np.asarray(g["rest_joints"], np.float64),
            height=float(norm.scale), repose_rots=np.asarray(g["rotations"][others], np.float64), valid=valid,
        )


def iter_samples(dataset: str | Path, split: str = "test", limit: int | None = None,
                 repose_frames: int = 4, poses_per_character: int | None = None) -> Iterator[Sample]:
    """Test samples of a dataset folder or of ``autorig pose`` folders (see the module docstring)."""
    from autorig.data.dataset import joint_placed, source_kind

    n = 0
    pose_dirs = _pose_folders(Path(dataset))
    if pose_dirs:
        for d in pose_dirs:
            for s in samples_from_pose_folder(d, repose_frames, poses_per_character):
                if limit is not None and n >= limit:
                    return
                yield s
                n += 1
        return
    for f in shard_files(dataset, split):
        s = _load_npz(f)
        need = ("faces", "weights", "rest_verts", "rest_joints", "verts", "joints", "rotations", "norm_scale")
        missing = [k for k in need if k not in s]
        if missing:
            raise InputError(f"{f}: not a dataset shard (missing {', '.join(missing)})")
        P = len(s["verts"])
        clips = [str(c) for c in s.get("clips", np.array([""] * P))]
        frames = [int(x) for x in s.get("frames", np.zeros(P, int))]
        char = str(s["character"]) if "character" in s else f.stem
        kind, valid = source_kind(s, char), ~joint_placed(s)
        for p in range(P if poses_per_character is None else min(P, poses_per_character)):
            if limit is not None and n >= limit:
                return
            # Re-pose with other poses of the character, other clips first.
            others = sorted((q for q in range(P) if q != p), key=lambda q: (clips[q] == clips[p], q))
            rr = s["rotations"][others[:repose_frames]] if others else s["rotations"][p:p + 1]
            yield Sample(
                id=f"{char}_{p:03d}", character=char, clip=clips[p], frame=frames[p],
                verts=np.asarray(s["verts"][p], np.float64), faces=np.asarray(s["faces"], np.int64),
                joints=np.asarray(s["joints"][p], np.float64), rotations=np.asarray(s["rotations"][p], np.float64),
                weights=np.asarray(s["weights"], np.float64), rest_verts=np.asarray(s["rest_verts"], np.float64),
                rest_joints=np.asarray(s["rest_joints"], np.float64), height=float(s["norm_scale"][p]),
                repose_rots=np.asarray(rr, np.float64), valid=valid, source_kind=kind,
            )
            n += 1


def samples_from_rigged(paths, clips: int = 3, frames_per_clip: int = 2, repose_frames: int = 4,
                        limit: int | None = None, seed: int = 0) -> Iterator[Sample]:
    """Test samples from rigged character files (FBX/GLB), posed with their own clips.

    Each character is mapped onto the 22 joints (:meth:`RiggedCharacter.to_22`), turned
    into the canonical bind frame, and posed by LBS with the 22-joint weights at
    ``frames_per_clip`` evenly spaced interior frames of ``clips`` clips spread evenly over
    the file's clip list, with a random yaw per pose (seeded), then
    normalised into the network frame like the dataset builder does. Joints the rig
    lacks (toes on Quaternius's rig) are invalid for the joint metrics.
    """
    from autorig.geometry.kinematics import lbs, lbs_matrices, posed_joints_from_rotations
    from autorig.data.characters import canonical_rotation
    from autorig.geometry.normalize import fit_normalization
    from autorig.io.character import load_rigged

    rng = np.random.default_rng(seed)
    n = 0
    par = list(sk.PARENTS)
    for path in paths:
        path = Path(path)
        c22 = load_rigged(path).to_22()
        valid = np.all(np.isfinite(c22.rest_joints), axis=1)
        rj = c22.rest_joints.copy()
        for t in sk.TOPO_ORDER:  # missing joints ride on their parent (their weights are 0)
            if not valid[t]:
                rj[t] = rj[sk.PARENTS[t]] if sk.PARENTS[t] >= 0 else np.nanmean(rj, axis=0)
        # The canonical bind frame of docs/DESIGN.md (Y up, facing +Z, left on +X), found
        # from the T-posed skeleton as the dataset builder does.
        Rup = canonical_rotation(rj)
        rest = c22.rest_verts @ Rup.T
        rj = rj @ Rup.T
        H = float(np.ptp(rest[:, 1]))
        off = np.array([rj[0, 0], rest[:, 1].min(), rj[0, 2]])
        rest_n = (rest - off) / H
        rj_n = (rj - off) / H
        poses = []
        # Clips spread over the file's list (files often group similar clips together).
        picks = np.unique(np.linspace(0, len(c22.clips) - 1, min(clips, len(c22.clips))).round().astype(int)) \
            if c22.clips else []
        for ci in picks:
            clip = c22.clips[ci]
            T = clip.num_frames
            for f in np.unique(np.linspace(0, T - 1, frames_per_clip + 2)[1:-1].round().astype(int)):
                G = Rup @ clip.global_rot[f] @ Rup.T
                poses.append((clip.name, int(f), G))
        if not poses:
            poses.append(("bind", 0, np.tile(np.eye(3), (sk.NUM_JOINTS, 1, 1))))
        allG = np.stack([p[2] for p in poses])
        char = path.stem
        for p, (cname, f, G) in enumerate(poses):
            if limit is not None and n >= limit:
                return
            yaw = rng.uniform(0, 2 * np.pi)
            Ry = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
            Gp = np.einsum("ab,jbc->jac", Ry, G)
            pj = np.asarray(posed_joints_from_rotations(Gp, rj_n, par))
            pv = np.asarray(lbs(rest_n, c22.weights, lbs_matrices(Gp, pj, rj_n)))
            norm = fit_normalization(pv, up_axis="Y")
            others = [q for q in range(len(poses)) if q != p]
            others.sort(key=lambda q: (poses[q][0] == cname, q))
            rr = allG[others[:repose_frames]] if others else allG[p:p + 1]
            yield Sample(
                id=f"{char}_{p:03d}", character=char, clip=cname, frame=f,
                verts=norm.apply(pv), faces=np.asarray(c22.faces, np.int64), joints=norm.apply(pj),
                rotations=Gp, weights=np.asarray(c22.weights, np.float64), rest_verts=rest_n, rest_joints=rj_n,
                height=float(norm.scale), repose_rots=rr, valid=valid, source_kind="real",
            )
            n += 1


# --------------------------------------------------------------------------------------
# Predictions and methods
# --------------------------------------------------------------------------------------


@dataclass
class Prediction:
    """A method's rig for one sample, in the sample's (network) frame.

    Attributes:
        joints: (N, 3) posed joints; parents: (N,).
        weights22: (V, 22) skin weights over the 22 joints, or None.
        bind_joints: (22, 3) T-pose joints, or None; unposed_verts: (V, 3) T-pose mesh, or None.
        global_rot: (22, 3, 3) bind -> posed global rotations, or None.
        same_topology: joints are the 22, in order.
        warnings: what went wrong without stopping the method.
    """

    joints: np.ndarray
    parents: np.ndarray = field(default_factory=sk.parents_array)
    weights22: np.ndarray | None = None
    bind_joints: np.ndarray | None = None
    unposed_verts: np.ndarray | None = None
    global_rot: np.ndarray | None = None
    same_topology: bool = True
    warnings: list[str] = field(default_factory=list)


class Method:
    name = "method"

    def predict(self, sample: Sample) -> Prediction:  # pragma: no cover - interface
        raise NotImplementedError


class GTJointsMethod(Method):
    """The ground truth, unposed through the same inverse LBS as everyone else."""

    name = "gt_joints"

    def predict(self, sample: Sample) -> Prediction:
        from autorig.geometry.kinematics import bind_joints_from_pose, inverse_lbs, lbs_matrices

        par = list(sk.PARENTS)
        bind = np.asarray(bind_joints_from_pose(sample.joints, sample.rotations, par))
        Mx = lbs_matrices(sample.rotations, sample.joints, bind)
        un = np.asarray(inverse_lbs(sample.verts, sample.weights, Mx))
        return Prediction(sample.joints.copy(), weights22=sample.weights.copy(), bind_joints=bind, unposed_verts=un,
                          global_rot=sample.rotations.copy())


class TemplateFitMethod(Method):
    name = "template_fit"

    def __init__(self, **kw):
        from autorig.baselines.template_fit import TemplateFit

        self.fit = TemplateFit(**kw)

    def predict(self, sample: Sample) -> Prediction:
        from autorig.evaluate.ik import unpose_with_ik

        joints, w = self.fit.run(sample.verts, sample.faces)
        un, bind, R = unpose_with_ik(sample.verts, w, joints)
        return Prediction(joints, weights22=w, bind_joints=bind, unposed_verts=un, global_rot=np.asarray(R),
                          warnings=list(self.fit.warnings))


class OursMethod(Method):
    """The pipeline (imported when first used, so the evaluator works without it)."""

    name = "ours"

    def __init__(self, weights: str | None = None, device: str = "cpu"):
        try:
            from autorig.pipeline import Pipeline
        except ImportError as exc:
            raise InputError(f"method {self.name!r} needs autorig.pipeline ({exc})") from exc
        self.pipe = Pipeline(weights=weights, device=device)

    def _run(self, sample: Sample):
        res = self.pipe.run((sample.verts, sample.faces), up_axis="Y")
        joints = getattr(res, "posed_joints", None)
        if joints is None:
            joints = res.joints
        return res, np.asarray(joints, np.float64)

    def predict(self, sample: Sample) -> Prediction:
        res, joints = self._run(sample)
        return Prediction(joints, weights22=np.asarray(res.weights, np.float64),
                          bind_joints=np.asarray(res.bind_joints, np.float64),
                          unposed_verts=np.asarray(res.unposed_verts, np.float64),
                          global_rot=np.asarray(res.global_rot, np.float64),
                          warnings=list(getattr(res, "warnings", [])))


class OursIKMethod(OursMethod):
    """JointNet joints and SkinNet weights, rotations from swing IK instead of RotNet."""

    name = "ours_ik"

    def predict(self, sample: Sample) -> Prediction:
        from autorig.evaluate.ik import unpose_with_ik

        res, joints = self._run(sample)
        w = np.asarray(res.weights, np.float64)
        un, bind, R = unpose_with_ik(sample.verts, w, joints)
        return Prediction(joints, weights22=w, bind_joints=bind, unposed_verts=un, global_rot=np.asarray(R),
                          warnings=list(getattr(res, "warnings", [])))


class TrueJointsMethod(OursMethod):
    """The pipeline with the true posed joints given: what is left when JointNet is perfect."""

    name = "true_joints"

    def _run(self, sample: Sample):
        from autorig.io.joints_file import GivenJoints

        given = GivenJoints({n: np.asarray(sample.joints[i], np.float64) for i, n in enumerate(sk.JOINT_NAMES)},
                            source="ground truth")
        res = self.pipe.run((sample.verts, sample.faces), up_axis="Y", given_joints=given)
        return res, np.asarray(res.posed_joints, np.float64)


class TrueJointsRotationsMethod(TrueJointsMethod):
    """True joints and true rotations, SkinNet's weights: what is left when JointNet and RotNet
    are perfect."""

    name = "true_joints_rotations"

    def predict(self, sample: Sample) -> Prediction:
        from autorig.geometry.kinematics import bind_joints_from_pose, inverse_lbs, lbs_matrices

        res, _ = self._run(sample)
        w = np.asarray(res.weights, np.float64)
        bind = np.asarray(bind_joints_from_pose(sample.joints, sample.rotations, list(sk.PARENTS)))
        un = np.asarray(inverse_lbs(sample.verts, w, lbs_matrices(sample.rotations, sample.joints, bind)))
        return Prediction(sample.joints.copy(), weights22=w, bind_joints=bind, unposed_verts=un,
                          global_rot=sample.rotations.copy(), warnings=list(getattr(res, "warnings", [])))


METHODS: dict[str, Callable[..., Method]] = {
    "ours": OursMethod,
    "ours_ik": OursIKMethod,
    "true_joints": TrueJointsMethod,
    "true_joints_rotations": TrueJointsRotationsMethod,
    "template_fit": TemplateFitMethod,
    "gt_joints": GTJointsMethod,
}


def make_method(name: str, weights: str | None = None, device: str = "cpu") -> Method:
    if name not in METHODS:
        raise InputError(f"unknown method {name!r}; choose from {', '.join(METHODS)} or use --external NAME=DIR")
    if issubclass(METHODS[name], OursMethod):  # the pipeline's methods: they need its weights
        return METHODS[name](weights=weights, device=device)
    return METHODS[name]()


# --------------------------------------------------------------------------------------
# External predictions
# --------------------------------------------------------------------------------------


@dataclass
class ExternalRig:
    names: list[str]
    joints: np.ndarray  # (N, 3)
    parents: np.ndarray  # (N,)
    weights: np.ndarray | None  # (V, N) per joint, or None
    kind: str


def read_rignet_txt(path: Path, num_verts: int | None = None) -> ExternalRig:
    """A RigNet rig txt (``joints``/``root``/``hier``/``skin`` lines), via :mod:`autorig.io.exchange`."""
    from autorig.io.exchange import read_rignet_rig

    rig = read_rignet_rig(path, num_verts)
    w = None if rig.weights is None else np.asarray(rig.weights, np.float64)
    return ExternalRig(list(rig.names), np.asarray(rig.joints, np.float64), np.asarray(rig.parents, np.int64), w,
                       "rignet")


def read_pinocchio(skel_path: Path, attach_path: Path | None) -> ExternalRig:
    """Pinocchio's ``skeleton.out`` (+ ``attachment.out``), via :mod:`autorig.io.exchange`.

    Bone weights go to the joint that rotates each bone (its parent end)."""
    from autorig.io.exchange import read_pinocchio as _read

    rig = _read(skel_path, attach_path)
    J = len(rig.joints)
    names = list(PINOCCHIO_JOINTS) if J == len(PINOCCHIO_JOINTS) else [f"joint{i}" for i in range(J)]
    w = rig.joint_weights() if rig.bone_weights is not None else None
    return ExternalRig(names, np.asarray(rig.joints, np.float64), np.asarray(rig.parents, np.int64), w, "pinocchio")


def _external_to_22(rig: ExternalRig, gt_joints: np.ndarray) -> np.ndarray:
    """(N,) target joint (0..21) of each external joint: by name if names map well, else Hungarian."""
    if rig.kind == "pinocchio" and rig.names[0] == PINOCCHIO_JOINTS[0]:
        tgt = np.array([sk.JOINT_INDEX[PINOCCHIO_TO_22[n]] for n in rig.names])
        return tgt
    jm = sk.match_skeleton(rig.names, rig.parents)
    if (jm.source_of >= 0).sum() >= 18:
        return np.asarray(jm.target_of)
    r, c, _ = M.hungarian_match(rig.joints, gt_joints)
    tgt = np.full(len(rig.joints), -1)
    tgt[r] = c
    # Unmatched joints fold into their nearest matched ancestor (their weights move with it).
    for j in range(len(tgt)):
        k = j
        while tgt[j] < 0 and rig.parents[k] >= 0:
            k = int(rig.parents[k])
            tgt[j] = tgt[k]
        if tgt[j] < 0:
            tgt[j] = 0
    return tgt


class ExternalMethod(Method):
    """Predictions another program wrote, one file (pair) per sample id."""

    def __init__(self, name: str, folder: str | Path):
        self.name = name
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputError(f"--external {name}: {self.folder} is not a folder")

    def find(self, sid: str) -> ExternalRig | None:
        d = self.folder
        for p in (d / f"{sid}_rig.txt", d / f"{sid}.txt"):
            if p.is_file():
                return read_rignet_txt(p, self.num_verts)
        for skel, att in ((d / sid / "skeleton.out", d / sid / "attachment.out"),
                          (d / f"{sid}_skeleton.out", d / f"{sid}_attachment.out")):
            if skel.is_file():
                return read_pinocchio(skel, att if att.is_file() else None)
        return None

    num_verts: int | None = None

    def predict(self, sample: Sample) -> Prediction:
        self.num_verts = len(sample.verts)
        rig = self.find(sample.id)
        if rig is None:
            raise FileNotFoundError(f"no prediction for {sample.id} in {self.folder}")
        same = len(rig.joints) == sk.NUM_JOINTS and [sk.strip_prefix(n) for n in rig.names] == list(sk.JOINT_NAMES)
        w22 = None
        if rig.weights is not None and len(rig.weights) == len(sample.verts):
            tgt = _external_to_22(rig, sample.joints)
            w22 = rig.weights @ np.eye(sk.NUM_JOINTS)[tgt]
            s = w22.sum(1, keepdims=True)
            w22 = np.where(s > 0, w22 / np.where(s > 0, s, 1), 1.0 / sk.NUM_JOINTS)
        return Prediction(rig.joints, parents=rig.parents, weights22=w22, same_topology=same)


# --------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------

#: per pair of :data:`autorig.evaluate.metrics.COLLAPSE_PAIRS`: 1 where the pose has it collapsed (the
#: breakdown of ``pairs_collapsed``; NaN where the pair is not scored)
PAIR_COLLAPSE_KEYS = tuple(f"collapsed_{sk.JOINT_NAMES[a][4:]}" for a, _ in M.COLLAPSE_PAIRS)
METRIC_KEYS = ("mpjpe", "far_joints", "mirrored_joints", "pairs_collapsed", "s_emd", "iou", "precision", "recall", "cd_j2j", "cd_j2b", "cd_b2b",
               "skin_precision", "skin_recall", "skin_l1", "skin_dist_avg", "skin_dist_max",
               "unposed_error", "repose_error", "rot_err", "rot_err_nonleaf") + PAIR_COLLAPSE_KEYS
#: joints whose global rotation the posed joint positions constrain (leaves' are free)
NON_LEAF = np.array([j for j in range(sk.NUM_JOINTS) if j not in sk.LEAVES])


def score(sample: Sample, pred: Prediction, tolerance: np.ndarray) -> tuple[dict[str, float], np.ndarray]:
    """All metrics of one prediction.

    Returns:
        ``(metrics, per_joint (22,))``; per-joint errors in heights (NaN where a GT joint
        has no matched prediction); metrics that do not apply are NaN.
    """
    h = sample.height
    valid = np.asarray(sample.valid, bool)
    keep = np.nonzero(valid)[0]
    gt = sample.joints[keep]
    gt_par = _sub_parents(sk.parents_array(), keep)
    tol = np.asarray(tolerance)[keep]
    P = np.asarray(pred.joints, np.float64)
    ppar = np.asarray(pred.parents)
    if pred.same_topology and not valid.all():
        # Score the joints both rigs have.
        P, ppar = P[keep], _sub_parents(ppar, keep)
    out = {k: math.nan for k in METRIC_KEYS}
    per_joint = np.full(sk.NUM_JOINTS, np.nan)
    if pred.same_topology:
        out["mpjpe"] = M.mpjpe(P, gt, h)
        per_joint[keep] = M.per_joint_error(P, gt, h)
        # the partner's GT is needed even when it is not scored, so the full 22 go in
        full = np.asarray(pred.joints, np.float64)
        out["far_joints"], out["mirrored_joints"] = M.far_and_mirrored(full, sample.joints, h, valid)
        # 1 for a pose with any of its clavicles, hips, feet or hands collapsed: its mean is the share of poses
        collapsed = M.collapsed_pairs(full, sample.joints, valid)
        out["pairs_collapsed"] = float(collapsed.any())
        for key, c, scored in zip(PAIR_COLLAPSE_KEYS, collapsed, M.scored_pairs(sample.joints, valid)):
            out[key] = float(c) if scored else math.nan
    else:
        r, c, cost = M.hungarian_match(P, gt)
        out["mpjpe"] = float(cost[r, c].mean() / h)
        per_joint[keep[c]] = cost[r, c] / h
    out["s_emd"] = M.s_emd(P, gt, h, pred_parents=ppar, gt_parents=gt_par)
    out.update(M.joint_iou_pr(P, gt, tol, same_topology=pred.same_topology))
    out["cd_j2j"] = M.cd_j2j(P, gt, h)
    out["cd_j2b"] = M.cd_j2b(P, gt, h, pred_parents=ppar, gt_parents=gt_par)
    out["cd_b2b"] = M.cd_b2b(P, gt, h, pred_parents=ppar, gt_parents=gt_par)
    if pred.weights22 is not None:
        out.update(M.skinning_metrics(pred.weights22, sample.weights))
        out.update(M.skinning_deformation_distance(sample.rest_verts, pred.weights22, sample.weights,
                                                   sample.rest_joints, sample.repose_rots, 1.0))
    if pred.global_rot is not None and pred.same_topology:
        from autorig.geometry.rotations import geodesic_angle

        ang = np.degrees(np.asarray(geodesic_angle(np.asarray(pred.global_rot, np.float64), sample.rotations)))
        out["rot_err"] = float(ang[keep].mean())
        out["rot_err_nonleaf"] = float(ang[np.intersect1d(keep, NON_LEAF)].mean())
    if pred.unposed_verts is not None and pred.bind_joints is not None:
        un = pred.unposed_verts / h
        bj = pred.bind_joints / h
        out["unposed_error"] = M.unposed_error(un, sample.rest_verts, bj[0], sample.rest_joints[0], 1.0)
        if pred.weights22 is not None:
            out["repose_error"] = M.repose_error(un, pred.weights22, bj, sample.rest_verts, sample.weights,
                                                 sample.rest_joints, sample.repose_rots, 1.0)
    return out, per_joint


def _sub_parents(parents: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Parents of a joint subset: each kept joint's nearest kept ancestor (re-indexed)."""
    pos = {int(j): i for i, j in enumerate(keep)}
    out = np.full(len(keep), -1, np.int64)
    for i, j in enumerate(keep):
        a = int(parents[j])
        while a >= 0 and a not in pos:
            a = int(parents[a])
        out[i] = pos[a] if a >= 0 else -1
    return out


# --------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------


@dataclass
class Record:
    method: str
    sample: Sample
    metrics: dict[str, float]
    per_joint: np.ndarray
    seconds: float
    joints: np.ndarray | None
    parents: np.ndarray | None
    error: str = ""


def evaluate(samples: list[Sample], methods: list[Method], progress: Callable[[str], None] | None = None) -> list[Record]:
    """Score every method on every sample. A method failing on a sample is recorded, not fatal."""
    records: list[Record] = []
    for i, s in enumerate(samples):
        tol = M.local_shape_diameter(s.verts, s.faces, s.joints)
        for m in methods:
            t0 = time.perf_counter()
            try:
                pred = m.predict(s)
                dt = time.perf_counter() - t0
                met, pj = score(s, pred, tol)
                rec = Record(m.name, s, met, pj, dt, np.asarray(pred.joints), np.asarray(pred.parents))
            except InputError:
                raise
            except Exception as exc:  # one broken prediction must not lose the whole run
                rec = Record(m.name, s, {k: math.nan for k in METRIC_KEYS}, np.full(sk.NUM_JOINTS, np.nan),
                             time.perf_counter() - t0, None, None, f"{type(exc).__name__}: {exc}")
            records.append(rec)
            if progress:
                msg = rec.error or f"MPJPE {rec.metrics['mpjpe']:.4f}"
                progress(f"[{i + 1}/{len(samples)}] {s.id} {m.name}: {msg} ({rec.seconds:.1f} s)")
    return records


def _nanmean(x) -> float:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else math.nan


def summarise(records: list[Record]) -> tuple[dict[str, dict[str, float]], dict[str, int]]:
    """Mean of every metric per method (over samples that scored), and scored-sample counts."""
    out: dict[str, dict[str, float]] = {}
    counts: dict[str, int] = {}
    for name in dict.fromkeys(r.method for r in records):
        rs = [r for r in records if r.method == name]
        ok = [r for r in rs if not r.error]
        out[name] = {k: _nanmean([r.metrics[k] for r in ok]) for k in METRIC_KEYS}
        out[name]["seconds"] = _nanmean([r.seconds for r in ok])
        out[name]["failed"] = len(rs) - len(ok)
        counts[name] = len(ok)
    return out, counts


def summarise_groups(records: list[Record]) -> tuple[dict[str, dict[str, dict[str, float]]], dict[str, dict[str, int]]]:
    """Like :func:`summarise`, per method and per group (:func:`sample_groups`):
    ``({method: {group: metrics}}, {method: {group: scored samples}})``, groups in a fixed order
    (anny, real, unknown, T-pose; only those with samples)."""
    order = ("anny", "real", "unknown", "T-pose")
    out: dict[str, dict[str, dict[str, float]]] = {}
    counts: dict[str, dict[str, int]] = {}
    for name in dict.fromkeys(r.method for r in records):
        out[name], counts[name] = {}, {}
        for g in order:
            rs = [r for r in records if r.method == name and g in sample_groups(r.sample)]
            if not rs:
                continue
            sub, n = summarise(rs)
            out[name][g], counts[name][g] = sub[name], n[name]
    return out, counts


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    def w(p: Path):
        with open(p, "w", newline="") as f:
            cw = csv.writer(f)
            cw.writerow(header)
            cw.writerows(rows)

    _atomic_write(path, w)


def write_outputs(records: list[Record], out_dir: str | Path, header: str = "", plots: bool = True) -> dict:
    """per_sample.csv, per_character.csv, per_joint.csv, table.md, summary.json and the PNGs."""
    from autorig.evaluate.table import report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    keys = list(METRIC_KEYS)
    _write_csv(out / "per_sample.csv", ["method", "sample", "character", "source_kind", "clip", "frame", "tpose_input"]
               + keys + ["seconds", "error"],
               [[r.method, r.sample.id, r.sample.character, r.sample.source_kind, r.sample.clip, r.sample.frame,
                 int(is_tpose_input(r.sample))] + [r.metrics[k] for k in keys] + [r.seconds, r.error] for r in records])
    rows = []
    for name in dict.fromkeys(r.method for r in records):
        for ch in dict.fromkeys(r.sample.character for r in records):
            rs = [r for r in records if r.method == name and r.sample.character == ch and not r.error]
            if rs:
                rows.append([name, ch, len(rs)] + [_nanmean([r.metrics[k] for r in rs]) for k in keys])
    _write_csv(out / "per_character.csv", ["method", "character", "samples"] + keys, rows)
    pj_rows = []
    for name in dict.fromkeys(r.method for r in records):
        rs = [r for r in records if r.method == name and not r.error]
        if rs:
            with warnings.catch_warnings():  # a joint placed on every sample has no error: NaN, quietly
                warnings.simplefilter("ignore", RuntimeWarning)
                pj = np.nanmean(np.stack([r.per_joint for r in rs]), axis=0) if rs else np.full(22, np.nan)
            pj_rows.append([name] + [float(x) for x in pj])
    _write_csv(out / "per_joint.csv", ["method"] + list(sk.JOINT_NAMES), pj_rows)
    summary, counts = summarise(records)
    groups, group_counts = summarise_groups(records)
    text = report(summary, counts, header, groups=groups, group_counts=group_counts)
    _atomic_write(out / "table.md", lambda p: p.write_text(text))
    _atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(
        {"methods": summary, "counts": counts, "groups": groups, "group_counts": group_counts,
         "errors": [f"{r.method} {r.sample.id}: {r.error}" for r in records if r.error]}, indent=2, allow_nan=True)))
    if plots:
        from autorig.evaluate.plots import per_joint_chart, worst_cases

        per_joint_chart(pj_rows, out / "per_joint_error.png")
        worst_cases(records, out / "worst_cases.png")
    return summary


def export_meshes(samples: list[Sample], folder: str | Path) -> None:
    """Write each sample's posed mesh as ``{id}.obj`` (the frame external programs must answer in)."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    for s in samples:
        lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in s.verts]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in s.faces]
        _atomic_write(d / f"{s.id}.obj", lambda p, t="\n".join(lines) + "\n": p.write_text(t))
