"""Pose sources for the dataset builder: retargeted mocap and an anatomical random sampler.

Every source yields :class:`PoseSample` ``(clip_id, frame, local_rot)`` where
``local_rot`` (22, 3, 3) are local rotations for a 22-joint bind skeleton in its
T-pose (identity everywhere = the bind pose; see docs/DESIGN.md). Facing is not
part of a pose: the builder composes :func:`random_root_rotation` (a yaw about Y,
optionally a small tilt) onto the root of every sample.

* :class:`BvhPoseSource` -- BVH folders retargeted with :mod:`autorig.data.retarget`,
  keeping only frames that differ from the last kept one by a pose distance
  (:func:`select_distinct_frames`), not every n-th frame, after dropping frames
  no body can make (:func:`plausible_frames`: mocap glitches such as a head turned
  180 degrees for a whole clip).
* :class:`RandomPoseSource` -- a template-plus-noise sampler inside per-joint
  swing-twist limits (:data:`JOINT_LIMITS`), covering standing, walking and
  reaching as well as crouch, kneel, sitting, lying, arms overhead, crossed limbs
  and a twisted or bent spine. The mix is :data:`DEFAULT_MIX`.
* :class:`RestPoseSource` -- rest-like poses (exact T, A-pose at 30-50 degrees, arms
  down, arms forward) with small jitter: the bind poses users' characters come in.
* Each clip's frame 0 (:meth:`BvhPoseSource.first_frame_rotations`), the calibration
  T-pose of most mocap files, kept apart from key-frame selection so the builder can
  draw it as its own kind (``tpose_frames``).
* :func:`split_of` -- a deterministic hash split by clip id, so a test clip
  never appears in training; random poses are clips ``random:<k>``, rest-like ones
  ``rest:<kind>:<k>``.

The joint-limit parametrisation
-------------------------------
A joint's local rotation is ``L = exp(swing) @ exp(twist * a)``: a twist about the
bone's rest axis ``a`` (one world axis: Y for spine, neck, head and legs, X for
arms and hands, Z for feet and toes) followed by a swing whose rotation vector
is perpendicular to ``a``. Parameters are three angles in degrees laid out by
world axis ``(x, y, z)``: the component on the twist axis is the twist, the other
two are the swing's rotation-vector components. The decomposition is unique for
rotations below 180 degrees, so limits can be checked on any pose
(:func:`pose_parameters`, :func:`within_limits`).

Parameters are *anatomical*: the same numbers mean the same movement on either
side. Left and centre joints use them as they are; a right joint's actual
parameters are the mirror ``(x, -y, -z)`` (mirroring through the x = 0 plane
turns a rotation vector ``v`` into ``(v_x, -v_y, -v_z)``). Signs, for the left
side in our frame (X left, Y up, Z forward): spine/neck/head ``+x`` bends
forward, ``z`` bends sideways, ``y`` twists; arm ``+z`` raises, ``-y`` swings
forward, ``x`` twists; forearm ``-y`` flexes the elbow; hand ``z`` flexes the
wrist; thigh ``-x`` flexes the hip (leg forward), ``+z`` abducts, ``+y`` turns
the toes out; knee ``+x`` flexes; foot ``+x`` points the toes down; toe ``-x``
bends the toes up. The root (Hips) is not limited: it carries the body's
orientation (lying down is a root rotation).
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from autorig.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_quaternion
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS

log = logging.getLogger(__name__)

__all__ = [
    "PoseSample",
    "reference_tpose",
    "split_of",
    "DEFAULT_FRACTIONS",
    "random_root_rotation",
    "remove_heading",
    "pose_distance",
    "select_distinct_frames",
    "plausible_frames",
    "MAX_JOINT_ANGLE_DEG",
    "BvhPoseSource",
    "RandomPoseSource",
    "RestPoseSource",
    "REST_KINDS",
    "upper_arm_angles",
    "JOINT_LIMITS",
    "TEMPLATES",
    "DEFAULT_MIX",
    "params_to_local",
    "pose_parameters",
    "within_limits",
    "limit_arrays",
    "mirror_params",
]


@dataclass(frozen=True)
class PoseSample:
    """One pose for the 22-joint bind skeleton.

    Attributes:
        clip_id: the clip it came from (``bvh:<folder>/<file stem>`` or ``random:<k>``); splits go by it.
        frame: frame index within the clip (0 for random poses).
        local_rot: (22, 3, 3) float32 local rotations, identity = bind T-pose; no facing yaw applied.
    """

    clip_id: str
    frame: int
    local_rot: np.ndarray


def reference_tpose() -> np.ndarray:
    """A generic adult T-pose on the 22 joints, in the bind frame (Y up, facing +Z, feet at 0, height ~1).

    The target skeleton :class:`BvhPoseSource` retargets onto when no character is
    given. Proportions are round numbers of an average adult; T-pose bind
    characters differ from it only slightly in rest directions, which is what the
    retargeting depends on.

    Returns:
        (22, 3) float64.
    """
    left = {
        "Hips": (0.0, 0.530, 0.0), "Spine": (0.0, 0.590, -0.005), "Spine1": (0.0, 0.655, -0.008),
        "Spine2": (0.0, 0.720, -0.008), "Neck": (0.0, 0.840, -0.010), "Head": (0.0, 0.900, 0.005),
        "LeftShoulder": (0.025, 0.810, -0.005), "LeftArm": (0.095, 0.815, -0.010),
        "LeftForeArm": (0.255, 0.815, -0.012), "LeftHand": (0.395, 0.815, -0.005),
        "LeftUpLeg": (0.050, 0.500, 0.0), "LeftLeg": (0.052, 0.280, 0.005),
        "LeftFoot": (0.055, 0.045, -0.015), "LeftToeBase": (0.058, 0.010, 0.095),
    }
    out = np.zeros((NUM_JOINTS, 3))
    for n, p in left.items():
        out[JOINT_INDEX[n]] = p
        if n.startswith("Left"):
            out[JOINT_INDEX["Right" + n[4:]]] = (-p[0], p[1], p[2])
    return out


# ------------------------------------------------------------------------------------------------ splits

#: Fractions of clips per split.
DEFAULT_FRACTIONS: dict[str, float] = {"train": 0.8, "val": 0.1, "test": 0.1}


def split_of(clip_id: str, fractions: Mapping[str, float] | Sequence[float] = DEFAULT_FRACTIONS,
             seed: int = 0) -> str:
    """The split a clip belongs to: a stable hash of ``(seed, clip_id)`` cut by ``fractions``.

    Deterministic across runs, machines and Python versions (SHA-256, not ``hash()``);
    independent of which other clips exist, so adding a BVH folder never moves a clip.

    Args:
        clip_id: e.g. ``"bvh:cmu/salsa_01"`` or ``"random:17"``.
        fractions: ``{"train": .8, "val": .1, "test": .1}`` (any names, order kept) or a
            sequence ``(train, val, test)``. Normalised to sum 1.
        seed: a different seed gives a different, equally deterministic assignment.
    Returns:
        the split name.
    """
    if not isinstance(fractions, Mapping):
        fr = list(fractions)
        names = ["train", "val", "test"][: len(fr)] if len(fr) <= 3 else [f"split{i}" for i in range(len(fr))]
        fractions = dict(zip(names, fr))
    items = [(k, float(v)) for k, v in fractions.items()]
    if not items or any(v < 0 for _, v in items) or sum(v for _, v in items) <= 0:
        raise ValueError(f"split fractions must be non-negative and not all zero: {dict(items)}")
    total = sum(v for _, v in items)
    h = hashlib.sha256(f"{int(seed)}\x00{clip_id}".encode()).digest()
    u = int.from_bytes(h[:8], "big") / 2.0**64
    acc = 0.0
    for name, v in items:
        acc += v / total
        if u < acc:
            return name
    return next(name for name, v in reversed(items) if v > 0)


# --------------------------------------------------------------------------------------- root rotations


def random_root_rotation(rng: np.random.Generator, max_tilt_deg: float = 0.0) -> np.ndarray:
    """A random facing for a sample: uniform yaw about +Y, then a tilt of at most ``max_tilt_deg``.

    The tilt axis is uniform in the horizontal plane and its angle is drawn so that
    the tilted up axis is uniform over the spherical cap of that radius. The builder
    composes it on the left of the root: ``R_root' = random_root_rotation(...) @ R_root``
    (and rotates the root position with it).

    Args:
        rng: a numpy Generator.
        max_tilt_deg: 0 for yaw only.
    Returns:
        (3, 3) float64.
    """
    yaw = rng.uniform(0.0, 2.0 * np.pi)
    Ry = axis_angle_to_matrix(np.array([0.0, yaw, 0.0]))
    if max_tilt_deg <= 0:
        return Ry
    phi = rng.uniform(0.0, 2.0 * np.pi)
    cmax = np.cos(np.radians(max_tilt_deg))
    tilt = np.arccos(rng.uniform(cmax, 1.0))  # uniform on the cap
    axis = np.array([np.cos(phi), 0.0, np.sin(phi)])
    return axis_angle_to_matrix(axis * tilt) @ Ry


def _twist_angle(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed twist (radians, in (-pi, pi]) of ``R = S T`` about unit ``axis``."""
    q = matrix_to_quaternion(np.asarray(R, dtype=np.float64))
    return 2.0 * np.arctan2(q[..., :3] @ axis, q[..., 3])


def remove_heading(R: np.ndarray) -> np.ndarray:
    """Root rotations without their yaw about world Y: ``R = Yaw @ remove_heading(R)``.

    Args:
        R: (..., 3, 3).
    Returns:
        (..., 3, 3).
    """
    R = np.asarray(R, dtype=np.float64)
    # A left yaw factor of R is a right twist factor of R^T.
    yaw = _twist_angle(np.swapaxes(R, -1, -2), np.array([0.0, 1.0, 0.0]))
    aa = np.zeros(R.shape[:-2] + (3,))
    aa[..., 1] = yaw
    return axis_angle_to_matrix(aa) @ R


def _geodesic_np(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Angle of ``R1^T R2`` (radians), numpy, no gradients: atan2(|skew|, trace - 1) like
    :func:`autorig.geometry.rotations.geodesic_angle`, without torch's per-call overhead
    (key-frame selection calls it thousands of times on small batches)."""
    R = np.swapaxes(R1, -1, -2) @ R2
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.arctan2(np.linalg.norm(skew, axis=-1), tr - 1.0)


def _heading_free(L: np.ndarray) -> np.ndarray:
    L = np.array(L, dtype=np.float64, copy=True)
    L[..., 0, :, :] = remove_heading(L[..., 0, :, :])
    return L


def pose_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean geodesic angle (radians) between two poses' joint rotations, facing ignored.

    The root enters without its heading (:func:`remove_heading`), the other joints
    by their local rotations.

    Args:
        a, b: (..., 22, 3, 3) local rotations, broadcastable.
    Returns:
        (...) radians.
    """
    return _geodesic_np(_heading_free(a), _heading_free(b)).mean(-1)


def select_distinct_frames(local_rot: np.ndarray, min_distance_deg: float = 6.0, frame_step: int = 1,
                           max_frames: int | None = None) -> np.ndarray:
    """Greedy key-frame selection by pose distance.

    Frame 0 is kept; walking forward (every ``frame_step``-th frame), a frame is
    kept when its :func:`pose_distance` to the *last kept* frame exceeds
    ``min_distance_deg``. A static clip keeps one frame, a fast one many.
    ``max_frames`` then thins the kept list evenly.

    Args:
        local_rot: (T, 22, 3, 3).
    Returns:
        (K,) int64 sorted frame indices.
    """
    L = np.asarray(local_rot, dtype=np.float64)
    T = len(L)
    if T == 0:
        return np.zeros(0, dtype=np.int64)
    thr = np.radians(min_distance_deg)
    cand = np.arange(0, T, max(1, int(frame_step)))
    H = _heading_free(L[cand])
    keep = [0]
    key = 0  # position in cand of the last kept frame
    i = 1
    chunk = 256
    # Compare the candidates after the key frame with it in bulk; the first one over the
    # threshold becomes the new key.
    while i < len(cand):
        d = _geodesic_np(H[i: i + chunk], H[key][None]).mean(-1)
        over = np.nonzero(d > thr)[0]
        if len(over) == 0:
            i += chunk
            continue
        key = i + int(over[0])
        keep.append(int(cand[key]))
        i = key + 1
    keep_arr = np.asarray(keep, dtype=np.int64)
    if max_frames is not None and len(keep_arr) > max_frames:
        pick = np.unique(np.round(np.linspace(0, len(keep_arr) - 1, int(max_frames))).astype(np.int64))
        keep_arr = keep_arr[pick]
    return keep_arr


#: Largest plausible local rotation (degrees, total angle from the bind T-pose) per joint type.
#: Mocap has glitches no body can make -- a head turned 180 degrees for a whole salsa clip, a
#: wrist or ankle flipped for a second (Euler or marker-labelling flips); frames with any joint
#: beyond these are not poses to learn from. Generous: they only catch the impossible.
MAX_JOINT_ANGLE_DEG: dict[str, float] = {
    "Spine": 100.0, "Spine1": 100.0, "Spine2": 100.0, "Neck": 100.0, "Head": 100.0, "Shoulder": 75.0,
    "Arm": 180.0, "ForeArm": 175.0, "Hand": 130.0, "UpLeg": 170.0, "Leg": 170.0, "Foot": 110.0, "ToeBase": 100.0,
}


def plausible_frames(local_rot: np.ndarray, max_angle_deg: Mapping[str, float] = MAX_JOINT_ANGLE_DEG) -> np.ndarray:
    """(T,) bool: no joint rotated beyond :data:`MAX_JOINT_ANGLE_DEG` (the root is free).

    Args:
        local_rot: (T, 22, 3, 3).
    """
    L = np.asarray(local_rot, dtype=np.float64)
    tr = L[..., 0, 0] + L[..., 1, 1] + L[..., 2, 2]
    ang = np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))
    lim = np.array([180.0 if _limit_key(n) is None else float(max_angle_deg.get(_limit_key(n), 180.0))
                    for n in JOINT_NAMES])
    return np.all(ang <= lim + 1e-9, axis=-1)


# --------------------------------------------------------------------------------------- mocap source


def _clip_id(path: Path) -> str:
    return f"bvh:{path.parent.name}/{path.stem}"


def _find_bvh(paths: Iterable[str | Path]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.suffix.lower() == ".bvh" and q.is_file()))
        elif p.is_file():
            out.append(p)
    seen: set[Path] = set()
    uniq = []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            uniq.append(p)
    return uniq


class BvhPoseSource:
    """Poses from BVH files, retargeted onto a 22-joint bind skeleton.

    Args:
        paths: BVH files and/or folders (searched recursively); missing paths are ignored.
        target_rest_joints: (22, 3) bind joints to retarget onto; default :func:`reference_tpose`.
            Use :meth:`for_skeleton` to re-target the same kept frames onto a character.
        min_distance_deg: key-frame threshold of :func:`select_distinct_frames` (mean joint
            rotation change since the last kept frame).
        frame_step: only every n-th frame is a candidate (mocap at 120 fps is oversampled).
        max_frames_per_clip: cap on kept frames per clip (evenly thinned), None for no cap.
        user_map: joint-name overrides for :func:`autorig.skeleton.match_skeleton`.
        up_axis: force the files' up axis (default: read from each rest pose).
        reader: ``path -> Motion``; default :func:`autorig.io.bvh.read_bvh`.
        drop_implausible: drop frames failing :func:`plausible_frames` (mocap glitches) before
            key-frame selection; counts per clip in :attr:`dropped`.

    Clip ids are ``bvh:<parent folder name>/<file stem>`` (a root listing several convention
    folders, e.g. the whole motion folder, gives ``bvh:cmu/salsa_01``,
    ``bvh:cmu_iclone_DragonForged/001_01``, ...; a clash adds the grandparent). They do not
    depend on which root listed the file, so splits stay put when roots change. Files whose
    rest pose is no standing body (bone-local offsets, as Reallusion's CC_Base exports) are
    rebased onto their frame 0 (:func:`autorig.data.retarget.upright_rest_motion`). Files
    that cannot be read or matched (no Hips, not a biped), and clips with no plausible frame,
    are skipped and listed in :attr:`skipped`.
    """

    def __init__(
        self,
        paths: Iterable[str | Path] | str | Path,
        *,
        target_rest_joints: np.ndarray | None = None,
        min_distance_deg: float = 6.0,
        frame_step: int = 4,
        max_frames_per_clip: int | None = None,
        user_map: dict[str, str | None] | None = None,
        up_axis: str | None = None,
        reader: Callable[[Path], Any] | None = None,
        drop_implausible: bool = True,
    ):
        if isinstance(paths, (str, Path)):
            paths = [paths]
        self.files = _find_bvh(paths)
        self.target_rest_joints = (reference_tpose() if target_rest_joints is None
                                   else np.asarray(target_rest_joints, dtype=np.float64).reshape(NUM_JOINTS, 3))
        self.min_distance_deg = float(min_distance_deg)
        self.frame_step = int(frame_step)
        self.max_frames_per_clip = max_frames_per_clip
        self.user_map = user_map
        self.up_axis = up_axis
        self._reader = reader
        self.drop_implausible = bool(drop_implausible)
        self.skipped: list[tuple[str, str]] = []
        self.dropped: dict[str, int] = {}
        # clip id -> (the motion's kept frames, their indices); shared by for_skeleton() copies
        self._motions: dict[str, tuple[Any, np.ndarray]] | None = None
        self._cache: dict[str, np.ndarray] = {}
        # clip id -> the clip's frame 0 alone (when plausible), and its retargeted rotations
        self._first: dict[str, Any] = {}
        self._first_cache: dict[str, np.ndarray] = {}

    # -- loading
    def _read(self, path: Path) -> Any:
        if self._reader is not None:
            return self._reader(path)
        from autorig.io.bvh import read_bvh

        return read_bvh(path)

    def _load(self) -> dict[str, tuple[Any, np.ndarray]]:
        if self._motions is not None:
            return self._motions
        from autorig.data.retarget import retarget_motion, upright_rest_motion

        motions: dict[str, tuple[Any, np.ndarray]] = {}
        ids_seen: dict[str, Path] = {}
        for path in self.files:
            cid = _clip_id(path)
            if cid in ids_seen:
                cid = f"bvh:{path.parent.parent.name}/{path.parent.name}/{path.stem}"
            ids_seen[cid] = path
            try:
                # A rest pose that is no standing body (bone-local offsets) is rebased onto frame 0 here,
                # on the whole clip, so every subset below shares one rest.
                motion = upright_rest_motion(self._read(path), user_map=self.user_map)
                # Only every frame_step-th frame is a candidate: retarget just those.
                cand = np.arange(0, int(motion.rotations.shape[0]), max(1, self.frame_step))
                ref = retarget_motion(_subset_motion(motion, cand), self.target_rest_joints,
                                      user_map=self.user_map, up_axis=self.up_axis)
            except Exception as e:  # noqa: BLE001 -- one bad file must not stop a dataset build
                log.warning("skipping %s: %s", path, e)
                self.skipped.append((str(path), f"{type(e).__name__}: {e}"))
                continue
            ok = plausible_frames(ref.local_rot) if self.drop_implausible else np.ones(len(cand), dtype=bool)
            self.dropped[cid] = int((~ok).sum())
            if not ok.any():
                log.warning("skipping %s: no frame with plausible joint rotations", path)
                self.skipped.append((str(path), "no frame with plausible joint rotations (mocap glitch)"))
                continue
            if ok[0]:  # frame 0 (often the calibration T-pose) for the tpose_frames kind
                self._first[cid] = _subset_motion(motion, np.array([0]))
                self._first_cache[cid] = ref.local_rot[0].astype(np.float32)
            good = np.flatnonzero(ok)
            keep = good[select_distinct_frames(ref.local_rot[good], self.min_distance_deg, 1, self.max_frames_per_clip)]
            # Keep only the kept frames of the motion: for_skeleton() re-targets those, and whole
            # 120 fps clips would cost ~10 MB each per worker process.
            motions[cid] = (_subset_motion(motion, cand[keep]), cand[keep])
            self._cache[cid] = ref.local_rot[keep].astype(np.float32)
        self._motions = motions
        return motions

    # -- views
    @property
    def clip_ids(self) -> list[str]:
        return list(self._load().keys())

    def frames(self, clip_id: str) -> np.ndarray:
        """Kept frame indices of a clip."""
        return self._load()[clip_id][1]

    def clip_rotations(self, clip_id: str) -> np.ndarray:
        """(K, 22, 3, 3) float32 local rotations of the kept frames of a clip."""
        motions = self._load()
        if clip_id not in self._cache:
            from autorig.data.retarget import retarget_motion

            kept_motion, _ = motions[clip_id]
            r = retarget_motion(kept_motion, self.target_rest_joints, user_map=self.user_map, up_axis=self.up_axis)
            self._cache[clip_id] = r.local_rot.astype(np.float32)
        return self._cache[clip_id]

    @property
    def first_frame_clips(self) -> list[str]:
        """Clip ids whose frame 0 is plausible (the ``tpose_frames`` pose kind), in clip order."""
        self._load()
        return [c for c in self._motions if c in self._first]

    def first_frame_rotations(self, clip_id: str) -> np.ndarray:
        """(22, 3, 3) float32 local rotations of a clip's frame 0 (whether or not key-frame selection kept it).

        Frame 0 is where most mocap files hold their calibration pose (a T-pose for the CMU
        conversions) -- the pose a user's character file is often in.
        """
        self._load()
        if clip_id not in self._first_cache:
            from autorig.data.retarget import retarget_motion

            r = retarget_motion(self._first[clip_id], self.target_rest_joints, user_map=self.user_map,
                                up_axis=self.up_axis)
            self._first_cache[clip_id] = r.local_rot[0].astype(np.float32)
        return self._first_cache[clip_id]

    def for_skeleton(self, rest_joints: np.ndarray) -> "BvhPoseSource":
        """The same clips and kept frames, retargeted onto another bind skeleton (a character's)."""
        other = object.__new__(BvhPoseSource)
        other.__dict__.update(self.__dict__)
        other.target_rest_joints = np.asarray(rest_joints, dtype=np.float64).reshape(NUM_JOINTS, 3)
        other._motions = self._load()
        other._first = self._first
        other._cache = {}
        other._first_cache = {}
        other.skipped = list(self.skipped)
        return other

    def samples(self, split: str | None = None, fractions: Mapping[str, float] | Sequence[float] = DEFAULT_FRACTIONS,
                seed: int = 0) -> list[PoseSample]:
        """All kept poses, optionally only those whose clip is in ``split`` (see :func:`split_of`)."""
        out = []
        for cid in self.clip_ids:
            if split is not None and split_of(cid, fractions, seed) != split:
                continue
            rots = self.clip_rotations(cid)
            for f, R in zip(self.frames(cid), rots):
                out.append(PoseSample(cid, int(f), R))
        return out

    def __iter__(self) -> Iterator[PoseSample]:
        return iter(self.samples())

    def __len__(self) -> int:
        return sum(len(self.frames(c)) for c in self.clip_ids)


def _subset_motion(motion: Any, frames: np.ndarray) -> Any:
    """A shallow copy of an :class:`autorig.io.bvh.Motion` with only some frames."""
    import copy

    sub = copy.copy(motion)
    sub.rotations = motion.rotations[frames]
    sub.translations = motion.translations[frames]
    return sub


# ------------------------------------------------------------------------------------ joint limits

_X, _Y, _Z = 0, 1, 2

#: Per joint: (twist axis index, lower limits (x, y, z) deg, upper limits (x, y, z) deg), anatomical
#: parameters (see the module docstring). Values follow common range-of-motion tables, widened a
#: little because a skinning model should see the extremes; the spine's range is per segment (three
#: segments). Right joints use the same anatomical limits. The root has none.
JOINT_LIMITS: dict[str, tuple[int, tuple[float, float, float], tuple[float, float, float]]] = {
    "Spine": (_Y, (-20, -20, -20), (35, 20, 20)),
    "Spine1": (_Y, (-20, -20, -20), (35, 20, 20)),
    "Spine2": (_Y, (-20, -20, -20), (35, 20, 20)),
    "Neck": (_Y, (-35, -45, -30), (45, 45, 30)),
    "Head": (_Y, (-35, -40, -25), (35, 40, 25)),
    "Shoulder": (_X, (-15, -25, -10), (15, 20, 35)),
    "Arm": (_X, (-90, -120, -95), (90, 45, 100)),
    "ForeArm": (_X, (-90, -150, -10), (90, 0, 10)),
    "Hand": (_X, (-20, -30, -75), (20, 30, 75)),
    "UpLeg": (_Y, (-125, -40, -30), (30, 45, 70)),
    "Leg": (_Y, (0, -15, -5), (150, 15, 5)),
    "Foot": (_Z, (-35, -25, -25), (60, 25, 25)),
    "ToeBase": (_Z, (-60, -5, -5), (30, 5, 5)),
}


def _limit_key(name: str) -> str | None:
    if name == "Hips":
        return None
    for side in ("Left", "Right"):
        if name.startswith(side):
            return name[len(side):]
    return name


def limit_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(twist_axis (22,) int, lo (22, 3) deg, hi (22, 3) deg) anatomical limits; the root row is +-180."""
    axes = np.zeros(NUM_JOINTS, dtype=np.int64)
    lo = np.full((NUM_JOINTS, 3), -180.0)
    hi = np.full((NUM_JOINTS, 3), 180.0)
    axes[0] = _Y
    for j, n in enumerate(JOINT_NAMES):
        k = _limit_key(n)
        if k is None:
            continue
        a, l, h = JOINT_LIMITS[k]
        axes[j], lo[j], hi[j] = a, l, h
    return axes, lo, hi


_RIGHT = np.array([n.startswith("Right") for n in JOINT_NAMES])
_MIRROR_SIGN = np.array([1.0, -1.0, -1.0])
_FLIP = np.array([JOINT_INDEX["Right" + n[4:]] if n.startswith("Left") else
                  JOINT_INDEX["Left" + n[5:]] if n.startswith("Right") else j
                  for j, n in enumerate(JOINT_NAMES)])


def _anatomical_to_actual(p: np.ndarray) -> np.ndarray:
    p = np.array(p, dtype=np.float64, copy=True)
    p[..., _RIGHT, :] *= _MIRROR_SIGN
    return p


def mirror_params(p: np.ndarray, root: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Left/right mirror of a pose in anatomical parameters (and its root rotation vector in degrees).

    Sides swap as they are (anatomical values mean the same on both sides); centre
    joints and the root mirror their actual rotation: ``(x, -y, -z)``.
    """
    p = np.asarray(p, dtype=np.float64)
    out = p[..., _FLIP, :].copy()
    centre = ~np.array([n.startswith(("Left", "Right")) for n in JOINT_NAMES])
    out[..., centre, :] *= _MIRROR_SIGN
    return out, (None if root is None else np.asarray(root, dtype=np.float64) * _MIRROR_SIGN)


def params_to_local(params: np.ndarray, root_rotvec_deg: np.ndarray | None = None) -> np.ndarray:
    """Anatomical swing-twist parameters -> local rotations.

    Args:
        params: (..., 22, 3) degrees (the root row is ignored).
        root_rotvec_deg: (..., 3) root rotation vector in degrees, or None for identity.
    Returns:
        (..., 22, 3, 3) float64, ``L_j = exp(swing_j) exp(twist_j a_j)``.
    """
    axes, _, _ = limit_arrays()
    p = np.radians(_anatomical_to_actual(params))
    twist = np.zeros_like(p)
    onehot = np.eye(3)[axes]  # (22, 3)
    twist = p * onehot
    swing = p * (1.0 - onehot)
    L = np.asarray(axis_angle_to_matrix(swing)) @ np.asarray(axis_angle_to_matrix(twist))
    root = np.zeros(p.shape[:-2] + (3,)) if root_rotvec_deg is None else np.radians(np.asarray(root_rotvec_deg, float))
    L[..., 0, :, :] = axis_angle_to_matrix(np.broadcast_to(root, L.shape[:-3] + (3,)).copy())
    return L


def pose_parameters(local_rot: np.ndarray) -> np.ndarray:
    """Local rotations -> anatomical swing-twist parameters (inverse of :func:`params_to_local`).

    Args:
        local_rot: (..., 22, 3, 3).
    Returns:
        (..., 22, 3) degrees; the root row holds its rotation vector (actual, degrees).
    """
    axes, _, _ = limit_arrays()
    L = np.asarray(local_rot, dtype=np.float64)
    onehot = np.eye(3)[axes]
    q = np.asarray(matrix_to_quaternion(L))
    t = 2.0 * np.arctan2(np.sum(q[..., :3] * onehot, axis=-1), q[..., 3])
    t = (t + np.pi) % (2.0 * np.pi) - np.pi
    T = np.asarray(axis_angle_to_matrix(onehot * t[..., None]))
    S = L @ np.swapaxes(T, -1, -2)
    s = np.asarray(matrix_to_axis_angle(S)) * (1.0 - onehot)
    p = np.degrees(s + onehot * t[..., None])
    p[..., 0, :] = np.degrees(np.asarray(matrix_to_axis_angle(L[..., 0, :, :])))
    return _anatomical_to_actual(p)  # the mirror is its own inverse


def within_limits(local_rot: np.ndarray, tol_deg: float = 1e-3) -> np.ndarray:
    """(..., 22) bool: each joint's parameters inside :data:`JOINT_LIMITS` (the root is always True)."""
    _, lo, hi = limit_arrays()
    p = pose_parameters(local_rot)
    return np.all((p >= lo - tol_deg) & (p <= hi + tol_deg), axis=-1)


# -------------------------------------------------------------------------------------- templates

def _pose(**joints: Sequence[float]) -> dict[str, tuple[float, float, float]]:
    return {k: tuple(float(x) for x in v) for k, v in joints.items()}


def _sym(**joints: Sequence[float]) -> dict[str, tuple[float, float, float]]:
    """Joints named without a side apply to both sides (anatomical values)."""
    out = {}
    for k, v in joints.items():
        if k in ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase"):
            out["Left" + k] = tuple(v)
            out["Right" + k] = tuple(v)
        else:
            out[k] = tuple(v)
    return out


_ARMS_DOWN = _sym(Arm=(0, -5, -75), ForeArm=(0, -15, 0))

#: name -> (kind, anatomical joint parameters in degrees, root rotation vector in degrees).
#: "natural": everyday standing and moving; "extreme": the poses a character must still rig in.
TEMPLATES: dict[str, tuple[str, dict[str, tuple[float, float, float]], tuple[float, float, float]]] = {
    "t_pose": ("natural", {}, (0, 0, 0)),
    "a_pose": ("natural", _sym(Arm=(0, 0, -45)), (0, 0, 0)),
    "stand_relaxed": ("natural", {**_ARMS_DOWN, **_sym(Hand=(0, 0, -10))}, (0, 0, 0)),
    "walk": ("natural", {**_pose(LeftUpLeg=(-30, 0, 0), LeftLeg=(15, 0, 0), RightUpLeg=(15, 0, 0), RightLeg=(30, 0, 0),
                                 RightFoot=(10, 0, 0), LeftArm=(0, 25, -75), RightArm=(0, -30, -75),
                                 LeftForeArm=(0, -20, 0), RightForeArm=(0, -40, 0), Spine1=(0, 5, 0))}, (3, 0, 0)),
    "run": ("natural", {**_pose(LeftUpLeg=(-60, 0, 0), LeftLeg=(70, 0, 0), RightUpLeg=(20, 0, 0), RightLeg=(80, 0, 0),
                                RightFoot=(30, 0, 0), LeftArm=(0, 40, -70), RightArm=(0, -50, -70),
                                LeftForeArm=(0, -90, 0), RightForeArm=(0, -90, 0), Spine=(10, 0, 0), Spine1=(5, 8, 0))},
            (8, 0, 0)),
    "reach_forward": ("natural", _sym(Arm=(0, -85, -10), ForeArm=(0, -10, 0), Spine1=(10, 0, 0)), (5, 0, 0)),
    "wave": ("natural", {**_pose(LeftArm=(0, -10, 60), LeftForeArm=(0, -90, 0), LeftHand=(0, 0, 20),
                                 RightArm=(0, -5, -75), RightForeArm=(0, -15, 0))}, (0, 0, 0)),
    "hands_on_hips": ("natural", _sym(Arm=(72, 17, -61), ForeArm=(0, -64, 0), Hand=(0, 0, 20)), (0, 0, 0)),
    "look_around": ("natural", {**_ARMS_DOWN, "Neck": (10, 35, 0), "Head": (-5, 25, 5), "Spine2": (0, 12, 0)},
                    (0, 0, 0)),
    "pick_up": ("natural", {**_sym(UpLeg=(-50, 0, 5), Leg=(40, 0, 0), Foot=(-10, 0, 0), Arm=(0, -60, -60),
                                   ForeArm=(0, -20, 0)),
                            "Spine": (25, 0, 0), "Spine1": (25, 0, 0), "Spine2": (20, 0, 0),
                 "Neck": (-20, 0, 0)}, (30, 0, 0)),
    "star_jump": ("natural", _sym(Arm=(0, 0, 50), UpLeg=(0, 0, 30), Foot=(10, 0, -10)), (0, 0, 0)),
    # -- extreme
    "crouch": ("extreme", {**_sym(UpLeg=(-115, 10, 20), Leg=(135, 0, 0), Foot=(-30, 0, 0), Arm=(0, -70, -50),
                                  ForeArm=(0, -40, 0)), "Spine": (20, 0, 0), "Spine1": (15, 0, 0), "Spine2": (10, 0, 0),
                           "Neck": (-25, 0, 0)}, (25, 0, 0)),
    "squat_deep": ("extreme", {**_sym(UpLeg=(-120, 25, 35), Leg=(150, 0, 0), Foot=(-35, 0, 0), Arm=(0, -90, -20),
                                      ForeArm=(0, -10, 0)), "Spine": (10, 0, 0), "Spine1": (10, 0, 0)}, (20, 0, 0)),
    "kneel_both": ("extreme", {**_sym(UpLeg=(-5, 0, 5), Leg=(95, 0, 0), Foot=(45, 0, 0), ToeBase=(-20, 0, 0)),
                               **_ARMS_DOWN}, (0, 0, 0)),
    "kneel_one": ("extreme", {**_pose(LeftUpLeg=(-90, 0, 5), LeftLeg=(95, 0, 0), LeftFoot=(-10, 0, 0),
                                      RightUpLeg=(10, 0, 0), RightLeg=(100, 0, 0), RightFoot=(10, 0, 0),
                                      RightToeBase=(-55, 0, 0)), **_sym(Arm=(0, -30, -70), ForeArm=(0, -30, 0))},
                  (0, 0, 0)),
    "seiza": ("extreme", {**_sym(UpLeg=(-85, 0, 5), Leg=(150, 0, 0), Foot=(55, 0, 0), Arm=(0, -30, -75),
                                 ForeArm=(0, -60, 0))}, (0, 0, 0)),
    "sit_chair": ("extreme", {**_sym(UpLeg=(-90, 0, 8), Leg=(90, 0, 0), Arm=(0, -45, -70), ForeArm=(0, -50, 0)),
                              "Spine": (5, 0, 0)}, (0, 0, 0)),
    "sit_floor": ("extreme", {**_sym(UpLeg=(-85, 0, 10), Leg=(10, 0, 0), Foot=(15, 0, 0), Arm=(0, 30, -60),
                                     ForeArm=(0, -5, 0)), "Spine": (15, 0, 0), "Spine1": (10, 0, 0)}, (-10, 0, 0)),
    "sit_cross_legged": ("extreme", {**_sym(UpLeg=(-80, 40, 55), Leg=(140, 0, 0), Foot=(10, 0, 15), Arm=(0, -40, -70),
                                            ForeArm=(0, -70, 0)), "Spine": (15, 0, 0), "Spine1": (10, 0, 0)},
                         (0, 0, 0)),
    "lie_back": ("extreme", {**_sym(Arm=(0, 0, -60), UpLeg=(-5, 10, 10), Foot=(30, 0, 0))}, (-90, 0, 0)),
    "lie_front": ("extreme", {**_sym(Arm=(0, 20, 70), ForeArm=(0, -80, 0), Foot=(50, 0, 0)), "Neck": (-30, 0, 0),
                              "Head": (-20, 20, 0)}, (90, 0, 0)),
    "lie_side": ("extreme", {**_pose(LeftUpLeg=(-40, 0, 0), LeftLeg=(60, 0, 0), RightUpLeg=(-20, 0, 0),
                                     RightLeg=(40, 0, 0), LeftArm=(0, -70, -30), RightArm=(0, -90, 20),
                                     RightForeArm=(0, -100, 0)), "Neck": (0, 0, 20)}, (0, 0, 90)),
    "plank": ("extreme", {**_sym(Arm=(0, -90, -10), ForeArm=(0, -5, 0), Hand=(0, 0, 75), Foot=(-30, 0, 0),
                                 ToeBase=(-55, 0, 0)), "Neck": (-20, 0, 0)}, (80, 0, 0)),
    "arms_overhead": ("extreme", {**_sym(Shoulder=(0, 0, 30), Arm=(0, -10, 90), ForeArm=(0, -10, 0))}, (0, 0, 0)),
    "hands_behind_head": ("extreme", {**_sym(Shoulder=(0, 5, 20), Arm=(-90, 20, 32), ForeArm=(0, -97, 0),
                                             Hand=(0, 0, -30)), "Neck": (-10, 0, 0)}, (0, 0, 0)),
    "arms_crossed": ("extreme", {**_sym(Shoulder=(0, -15, 0), Arm=(25, -43, -59), ForeArm=(0, -95, 0))},
                     (0, 0, 0)),
    "hug_self": ("extreme", {**_sym(Shoulder=(0, -25, 5), Arm=(-10, -110, -10), ForeArm=(0, -110, 0),
                                    Hand=(0, 0, -20)), "Spine1": (10, 0, 0)}, (0, 0, 0)),
    "legs_crossed_standing": ("extreme", {**_pose(LeftUpLeg=(-18, 0, -12), RightUpLeg=(5, 0, -10), LeftFoot=(15, 0, 0),
                                                  RightLeg=(5, 0, 0)), **_ARMS_DOWN}, (0, 0, 0)),
    "high_kick": ("extreme", {**_pose(LeftUpLeg=(-115, 0, 10), LeftLeg=(5, 0, 0), LeftFoot=(30, 0, 0),
                                      RightUpLeg=(20, 0, 0), RightLeg=(10, 0, 0)), **_sym(Arm=(0, 20, -20),
                                                                                        ForeArm=(0, -60, 0)),
                              "Spine": (-10, 0, 0)}, (-20, 0, 0)),
    "lunge": ("extreme", {**_pose(LeftUpLeg=(-95, 0, 5), LeftLeg=(95, 0, 0), LeftFoot=(-5, 0, 0),
                                  RightUpLeg=(25, 0, 0), RightLeg=(25, 0, 0), RightFoot=(-10, 0, 0),
                                  RightToeBase=(-40, 0, 0)), **_sym(Arm=(0, 0, 80), ForeArm=(0, -5, 0))}, (0, 0, 0)),
    "spine_twist": ("extreme", {**_sym(Arm=(0, -30, -20), ForeArm=(0, -90, 0)), "Spine": (0, 18, 0),
                                "Spine1": (0, 18, 0), "Spine2": (0, 18, 0), "Neck": (0, 30, 0)}, (0, 0, 0)),
    "spine_bend_forward": ("extreme", {**_sym(UpLeg=(-70, 0, 5), Arm=(0, -80, -70), ForeArm=(0, -5, 0)),
                                       "Spine": (30, 0, 0), "Spine1": (30, 0, 0), "Spine2": (25, 0, 0),
                                       "Neck": (20, 0, 0)}, (70, 0, 0)),
    "spine_bend_back": ("extreme", {**_sym(Arm=(0, 20, 60), UpLeg=(15, 0, 0), Leg=(20, 0, 0)), "Spine": (-20, 0, 0),
                                    "Spine1": (-20, 0, 0), "Spine2": (-20, 0, 0), "Neck": (-30, 0, 0)}, (-10, 0, 0)),
    "spine_bend_side": ("extreme", {**_pose(LeftArm=(0, 0, 95), RightArm=(0, 0, -80)), "Spine": (0, 0, -18),
                                    "Spine1": (0, 0, -18), "Spine2": (0, 0, -18), "Neck": (0, 0, -15),
                                    **_pose(LeftUpLeg=(0, 0, 8), RightUpLeg=(0, 0, -8))}, (0, 0, -5)),
    "fetal": ("extreme", {**_sym(UpLeg=(-120, 0, 10), Leg=(145, 0, 0), Arm=(0, -100, -40), ForeArm=(0, -130, 0)),
                          "Spine": (30, 0, 0), "Spine1": (30, 0, 0), "Spine2": (25, 0, 0), "Neck": (30, 0, 0)},
              (0, 0, 90)),
}

#: Sampling mix: (probability, what). "natural"/"extreme" pick a template of that kind uniformly,
#: "uniform" draws every joint uniformly inside its limits (shrunk by ``uniform_shrink``), with a
#: root tilt of at most 30 degrees.
DEFAULT_MIX: tuple[tuple[float, str], ...] = ((0.45, "natural"), (0.40, "extreme"), (0.15, "uniform"))


class RandomPoseSource:
    """Random anatomically limited poses: templates from :data:`TEMPLATES` plus noise, and uniform draws.

    Pose ``k`` is a function of ``(seed, k)`` alone (its own generator), so any
    subset or order gives the same poses. Each pose is its own clip ``random:<k>``
    (frame 0), split like mocap clips by :func:`split_of`.

    Per pose: draw the kind from ``mix``; for a template, mirror it left/right with
    probability 1/2, add Gaussian noise of ``noise`` times 8% of each joint's range
    (the root gets ``root_noise_deg``), then clip every joint to its limits.

    Args:
        seed: the generator seed.
        count: number of poses.
        mix: ``((probability, kind), ...)`` with kinds "natural", "extreme", "uniform".
        noise: noise scale (0 gives the templates exactly, mirrored or not).
        root_noise_deg: std of the root's rotation-vector noise, degrees.
        uniform_shrink: the uniform kind samples in ``shrink * [lo, hi]``.
        templates: override :data:`TEMPLATES`.
    """

    def __init__(self, seed: int, count: int = 1000, *, mix: Sequence[tuple[float, str]] = DEFAULT_MIX,
                 noise: float = 1.0, root_noise_deg: float = 6.0, uniform_shrink: float = 0.85,
                 templates: Mapping[str, tuple[str, dict, tuple]] | None = None):
        self.seed = int(seed)
        self.count = int(count)
        self.mix = tuple((float(p), str(k)) for p, k in mix)
        kinds = {k for _, k in self.mix}
        if not kinds <= {"natural", "extreme", "uniform"} or sum(p for p, _ in self.mix) <= 0:
            raise ValueError(f"mix kinds must be natural/extreme/uniform with positive total: {self.mix}")
        self.noise = float(noise)
        self.root_noise_deg = float(root_noise_deg)
        self.uniform_shrink = float(uniform_shrink)
        self.templates = dict(TEMPLATES if templates is None else templates)
        _, self._lo, self._hi = limit_arrays()
        self._names = {kind: sorted(n for n, (k, _, _) in self.templates.items() if k == kind)
                       for kind in ("natural", "extreme")}
        for p, kind in self.mix:
            if kind != "uniform" and p > 0 and not self._names[kind]:
                raise ValueError(f"no templates of kind {kind!r}")
        self._tparams = {n: self._template_params(j) for n, (_, j, _) in self.templates.items()}

    @staticmethod
    def _template_params(joints: Mapping[str, Sequence[float]]) -> np.ndarray:
        p = np.zeros((NUM_JOINTS, 3))
        for name, v in joints.items():
            if name not in JOINT_INDEX or name == "Hips":
                raise ValueError(f"template joint {name!r} is not one of the 22 (or is the root)")
            p[JOINT_INDEX[name]] = v
        return p

    def describe(self, k: int) -> tuple[str, np.ndarray, np.ndarray]:
        """``(kind:template name, anatomical params (22, 3) deg, root rotation vector (3,) deg)`` of pose k."""
        if not 0 <= k < self.count:
            raise IndexError(k)
        rng = np.random.default_rng([self.seed, int(k)])
        probs = np.array([p for p, _ in self.mix])
        kind = self.mix[int(rng.choice(len(self.mix), p=probs / probs.sum()))][1]
        lo, hi = self._lo, self._hi
        if kind == "uniform":
            s = self.uniform_shrink
            params = rng.uniform(lo * s, hi * s)
            # root: tilt within 30 degrees (lying down is the templates' job)
            axis = rng.normal(size=3)
            axis[1] = 0.0
            axis /= max(np.linalg.norm(axis), 1e-12)
            root = axis * rng.uniform(0.0, 30.0)
            label = "uniform"
        else:
            name = self._names[kind][int(rng.integers(len(self._names[kind])))]
            params = self._tparams[name].copy()
            root = np.asarray(self.templates[name][2], dtype=np.float64)
            if rng.random() < 0.5:
                params, root = mirror_params(params, root)
                name += "~mirror"
            params = params + rng.normal(size=params.shape) * (0.08 * self.noise) * (hi - lo)
            root = root + rng.normal(size=3) * self.root_noise_deg
            label = f"{kind}:{name}"
        params = np.clip(params, lo, hi)
        params[0] = 0.0
        return label, params, root

    def sample(self, k: int) -> PoseSample:
        _, params, root = self.describe(k)
        L = params_to_local(params, root)
        return PoseSample(f"random:{k}", 0, L.astype(np.float32))

    def samples(self, split: str | None = None, fractions: Mapping[str, float] | Sequence[float] = DEFAULT_FRACTIONS,
                seed: int = 0) -> list[PoseSample]:
        """All poses, optionally only those in ``split`` (by :func:`split_of` on ``random:<k>``)."""
        return [self.sample(k) for k in range(self.count)
                if split is None or split_of(f"random:{k}", fractions, seed) == split]

    def __iter__(self) -> Iterator[PoseSample]:
        for k in range(self.count):
            yield self.sample(k)

    def __len__(self) -> int:
        return self.count


# ------------------------------------------------------------------------------------ rest-like poses

#: The rest-like kinds :class:`RestPoseSource` draws, and per kind the upper arm's range.
#: ``elevation``: degrees *below* horizontal in the body's frontal plane (T-pose 0, arms down
#: ~80); ``flexion``: shoulder flexion, degrees the arm swings forward from the side (arms forward
#: ~90). Ranges are what users' bind poses span: exact T, A-poses of 30-50 degrees (Mixamo,
#: Daz, VRoid, Unreal's mannequin), relaxed arms down, and the zombie pose of some scanned rigs.
REST_KINDS: dict[str, dict[str, tuple[float, float]]] = {
    "tpose": {"elevation": (-3.0, 3.0), "flexion": (-3.0, 3.0)},
    "apose": {"elevation": (30.0, 50.0), "flexion": (-3.0, 8.0)},
    "arms_down": {"elevation": (70.0, 85.0), "flexion": (-5.0, 12.0)},
    "arms_forward": {"elevation": (-10.0, 15.0), "flexion": (80.0, 100.0)},
}


def upper_arm_angles(local_rot: np.ndarray, rest_joints: np.ndarray | None = None) -> np.ndarray:
    """Upper-arm elevation and flexion (degrees) after FK, per side, in the pelvis' heading frame.

    Elevation: angle of the arm bone (Arm -> ForeArm) below the horizontal plane; flexion: the
    angle its horizontal part swings forward from the body's lateral axis (the root's own
    rotated X, heading only, so facing does not matter).

    Args:
        local_rot: (..., 22, 3, 3).
        rest_joints: (22, 3) T-pose bind skeleton; default :func:`reference_tpose`.
    Returns:
        (..., 2, 2) degrees: ``[side (left, right), (elevation, flexion)]``.
    """
    from autorig.geometry.kinematics import local_to_global, posed_joints_from_rotations
    from autorig.skeleton import PARENTS

    L = np.asarray(local_rot, dtype=np.float64)
    b = reference_tpose() if rest_joints is None else np.asarray(rest_joints, dtype=np.float64)
    G = np.asarray(local_to_global(L, list(PARENTS)))
    P = np.asarray(posed_joints_from_rotations(G, b, list(PARENTS)))
    # heading of the pelvis: its X axis projected on the floor
    lat = G[..., 0, :, 0].copy()
    lat[..., 1] = 0.0
    lat /= np.maximum(np.linalg.norm(lat, axis=-1, keepdims=True), 1e-12)
    fwd = np.cross(lat, np.array([0.0, 1.0, 0.0]))
    out = np.zeros(L.shape[:-3] + (2, 2))
    for i, (side, sign) in enumerate((("Left", 1.0), ("Right", -1.0))):
        v = P[..., JOINT_INDEX[side + "ForeArm"], :] - P[..., JOINT_INDEX[side + "Arm"], :]
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        out[..., i, 0] = np.degrees(np.arcsin(np.clip(-v[..., 1], -1.0, 1.0)))
        out[..., i, 1] = np.degrees(np.arctan2(np.sum(v * fwd, -1), sign * np.sum(v * lat, -1)))
    return out


class RestPoseSource:
    """Rest-like poses: T-pose, A-pose, arms down, arms forward, each with small jitter.

    The poses a user's character file is usually in (its bind pose), so the networks see
    them as well as motion. Built in the anatomical parameters of :class:`RandomPoseSource`
    (:func:`params_to_local`): the upper arm's elevation and flexion are drawn per side from
    the kind's range in :data:`REST_KINDS` and then hit exactly (measured after FK on
    :func:`reference_tpose`, so the clavicle and spine jitter are compensated); around them
    elbows bend a little (0-12 degrees), wrists, clavicles, spine, neck and head move a few
    degrees, legs stand slightly apart or together with small toe-out and knee bend. A
    fraction ``exact`` of poses are the kind's centre with no jitter at all.

    Pose ``k`` is a function of ``(seed, k)`` alone; its clip id is ``rest:<kind>:<k>`` (frame
    0), split by :func:`split_of` like every other clip.

    Args:
        seed: generator seed.
        count: number of poses.
        kinds: ``{kind: weight}`` over :data:`REST_KINDS` (default: equal weights).
        exact: probability of a jitter-free pose.
        jitter: scale of all jitter (0: every pose is its kind's arm angles with nothing else moved).
    """

    def __init__(self, seed: int, count: int = 1000, *, kinds: Mapping[str, float] | None = None,
                 exact: float = 0.1, jitter: float = 1.0):
        self.seed = int(seed)
        self.count = int(count)
        kinds = dict(kinds) if kinds else {k: 1.0 for k in REST_KINDS}
        unknown = set(kinds) - set(REST_KINDS)
        if unknown or any(v < 0 for v in kinds.values()) or sum(kinds.values()) <= 0:
            raise ValueError(f"rest kinds must be among {sorted(REST_KINDS)} with non-negative weights, "
                             f"not all zero: {kinds}")
        self.kinds = [k for k in REST_KINDS if kinds.get(k, 0) > 0]
        w = np.array([float(kinds[k]) for k in self.kinds])
        self._p = w / w.sum()
        self.exact = float(exact)
        self.jitter = float(jitter)
        _, self._lo, self._hi = limit_arrays()

    def kind_of(self, k: int) -> str:
        return self.kinds[int(np.random.default_rng([self.seed, int(k), 1]).choice(len(self.kinds), p=self._p))]

    def clip_id(self, k: int) -> str:
        return f"rest:{self.kind_of(k)}:{int(k)}"

    def targets(self, k: int) -> np.ndarray:
        """(2, 2) degrees: the (elevation, flexion) pose ``k`` gives each upper arm (left, right)."""
        return self._draw(k)[1]

    def _draw(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        if not 0 <= k < self.count:
            raise IndexError(k)
        kind = self.kind_of(k)
        rng = np.random.default_rng([self.seed, int(k), 2])
        rng_exact = rng.random()
        rng_ang = rng.uniform(size=(2, 2))
        rng_jit = rng.normal(size=(NUM_JOINTS, 3))
        rng_u = rng.uniform(size=(NUM_JOINTS, 3))
        ranges = REST_KINDS[kind]
        lo = np.array([ranges["elevation"][0], ranges["flexion"][0]])
        hi = np.array([ranges["elevation"][1], ranges["flexion"][1]])
        p = np.zeros((NUM_JOINTS, 3))
        if rng_exact < self.exact:
            return p, np.broadcast_to(0.5 * (lo + hi), (2, 2)).copy()
        tgt = lo + (hi - lo) * rng_ang  # (side, (elev, flex))
        j = self.jitter

        s = rng_jit * j
        for n in ("Spine", "Spine1", "Spine2"):
            p[JOINT_INDEX[n]] = s[JOINT_INDEX[n]] * (1.5, 1.5, 1.0)
        p[JOINT_INDEX["Neck"]] = s[JOINT_INDEX["Neck"]] * 3.0
        p[JOINT_INDEX["Head"]] = s[JOINT_INDEX["Head"]] * 3.0
        for side in ("Left", "Right"):
            J = lambda n: JOINT_INDEX[side + n]  # noqa: E731
            p[J("Shoulder")] = s[J("Shoulder")] * 2.0
            # elbow: a small flexion, a little forearm twist
            p[J("ForeArm")] = (s[J("ForeArm"), 0] * 5.0, -12.0 * j * rng_u[J("ForeArm"), 1], 0.0)
            p[J("Hand")] = s[J("Hand")] * (3.0, 4.0, 6.0)
            p[J("Arm"), 0] = s[J("Arm"), 0] * 5.0  # upper-arm twist
            # legs: apart (+z) or together, a little toe-out, an almost straight knee
            p[J("UpLeg")] = (s[J("UpLeg"), 0] * 3.0, s[J("UpLeg"), 1] * 4.0, -2.0 + 8.0 * j * rng_u[J("UpLeg"), 2])
            p[J("Leg")] = (5.0 * j * rng_u[J("Leg"), 0], 0.0, 0.0)
            p[J("Foot")] = s[J("Foot")] * (3.0, 3.0, 2.0)
            p[J("ToeBase")] = (s[J("ToeBase"), 0] * 3.0, 0.0, 0.0)
        p = np.clip(p, self._lo, self._hi)
        p[0] = 0.0
        return p, tgt

    def describe(self, k: int) -> tuple[str, np.ndarray]:
        """``(kind, anatomical params (22, 3) deg)`` of pose k, the arms aimed at their targets."""
        params, tgt = self._draw(k)
        kind = self.kind_of(k)
        if kind == "tpose" and not params.any():
            return kind, params  # the exact T-pose is the bind pose itself
        return kind, _aim_arms(params, tgt, self._lo, self._hi)

    def sample(self, k: int) -> PoseSample:
        kind, params = self.describe(k)
        return PoseSample(f"rest:{kind}:{int(k)}", 0, params_to_local(params).astype(np.float32))

    def samples(self, split: str | None = None, fractions: Mapping[str, float] | Sequence[float] = DEFAULT_FRACTIONS,
                seed: int = 0) -> list[PoseSample]:
        """All poses, optionally only those in ``split`` (by :func:`split_of` on their clip ids)."""
        return [self.sample(k) for k in range(self.count)
                if split is None or split_of(self.clip_id(k), fractions, seed) == split]

    def __iter__(self) -> Iterator[PoseSample]:
        for k in range(self.count):
            yield self.sample(k)

    def __len__(self) -> int:
        return self.count


def _arm_direction(elev: float, flex: float) -> np.ndarray:
    """(3,) unit direction of a left arm ``elev`` degrees below the horizontal, ``flex`` degrees
    forward of the lateral axis (+X)."""
    e, f = np.radians(elev), np.radians(flex)
    d = np.array([np.cos(e) * np.cos(f), -np.sin(e), np.cos(e) * np.sin(f)])
    return d


def _aim_arms(params: np.ndarray, tgt: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Set each upper arm's swing so the posed bone has the target (elevation, flexion).

    The swing is the shortest arc from the arm's rest direction to the target direction,
    in the frame its parent (the clavicle, after the spine) has in the pose -- so the target
    holds exactly whatever the jitter above did. The twist parameter is kept.
    """
    from autorig.geometry.kinematics import local_to_global
    from autorig.data.retarget import shortest_arc
    from autorig.skeleton import PARENTS

    p = np.array(params, dtype=np.float64, copy=True)
    b = reference_tpose()
    for i, side in enumerate(("Left", "Right")):
        j = JOINT_INDEX[side + "Arm"]
        p[j, 1:] = 0.0
        L = params_to_local(p)
        G = np.asarray(local_to_global(L, list(PARENTS)))
        sign = 1.0 if side == "Left" else -1.0
        d = _arm_direction(float(tgt[i, 0]), float(tgt[i, 1]))
        d[0] *= sign
        # the arm's twist about its bone stays; the swing takes its bone to d in world
        Gp = G[PARENTS[j]]
        twist_L = L[j]
        bone_now = Gp @ twist_L @ (b[JOINT_INDEX[side + "ForeArm"]] - b[j])
        S = Gp.T @ shortest_arc(bone_now, d) @ Gp  # swing in the parent's frame
        Lj = S @ twist_L
        full = L.copy()
        full[j] = Lj
        pp = pose_parameters(full)[j]
        p[j] = pp
    return np.clip(p, lo, hi)
