"""Torch datasets for the networks, read from dataset shards (docs/DESIGN.md).

Each dataset loads the fields its network needs from every shard of a split into
memory (float16 kept as stored) and indexes (shard, pose) pairs. Augmentation is
drawn from ``numpy.random.default_rng([seed, epoch, index])``, not from a global
RNG, so a sample's augmentation depends only on (seed, epoch, index): runs are
reproducible with any number of loader workers, and ``--resume`` mid-epoch sees
exactly the batches an uninterrupted run would.

Augmentations:
- JointNet: left/right mirror of the grid along x with the joint labels swapped
  (skeleton.FLIP_PERMUTATION) and random quarter turns of the grid about its
  vertical centre line (an exact voxel permutation; the builder already applies a
  continuous random yaw per pose, so resampling the grid, which blurs it, is not needed).
  Optionally (``shape_prob``) the shape itself is varied: each axis stretched by its own
  log-normal factor and the surface moved in or out by a constant (:func:`shape_jitter`),
  so that a network learning from few characters sees other proportions and thicknesses.
- RotNet: continuous random yaw of joints and rotations, mirror, and Gaussian joint
  noise (sigma drawn per sample up to ``noise_std`` character heights), or
  JointNet's own predictions when a predictions file is given.
- SkinNet: continuous yaw and mirror (bone distances are invariant under rigid
  motion; the mirror permutes them with BONE_FLIP_PERMUTATION), and optionally, with
  probability ``perturb_prob``, bone distances recomputed on the fly from perturbed
  joints (autorig.geometry.geodesic.bone_distances), as they will be at inference, or
  with probability ``prediction_prob`` JointNet's own predicted joints and the bone
  distances measured from them (``scripts/predicted_features.py``).
- RefineNet: JointNet's decoded joints (or the true joints with noise) jittered, and the mirror.
- FrontNet: RefineNet's, and the side labels of the input joints swapped in place (its answer flips).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterator

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from autorig.skeleton import BONE_FLIP_PERMUTATION, FLIP_PERMUTATION

_FLIP = np.asarray(FLIP_PERMUTATION)
_BONE_FLIP = np.asarray(BONE_FLIP_PERMUTATION)
_MIRROR = np.diag([-1.0, 1.0, 1.0])

#: Source kinds by item code (``item["kind"]``): validation reports each as its own rows.
KIND_NAMES = ("anny", "real", "unknown")


def read_shard(path: str | Path, keys=None) -> dict[str, np.ndarray]:
    """The data package's reference reader (never unpickles); only ``keys`` when given."""
    from autorig.data.dataset import load_shard

    return load_shard(path, keys)


def safe_name(character: str) -> str:
    """A character id as a file name (anything but letters, digits and ``._-`` becomes ``_``)."""
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in character)


def predicted_feature_path(folder: str | Path, character: str) -> Path:
    """``scripts/predicted_features.py``'s file for one character (SkinNet's inputs from
    JointNet's predictions): ``joints`` (P, 22, 3), ``bone_dist`` (P, V, 26)."""
    return Path(folder) / f"{safe_name(character)}.npz"


def shard_part(shards: list[Path], spec: str | None) -> list[Path]:
    """Every K-th shard from the I-th for ``spec`` "I/K" (0 <= I < K), all for None: the share of
    one of K parallel processes (``--part`` of the prediction scripts).

    Raises:
        ValueError: ``spec`` is not of that form.
    """
    if not spec:
        return shards
    try:
        i, k = (int(v) for v in spec.split("/"))
        assert 0 <= i < k
    except (ValueError, AssertionError):
        raise ValueError(f"--part {spec!r}: expected I/K with 0 <= I < K") from None
    return shards[i::k]


def spread_per_kind(kinds, n: int) -> list[int]:
    """Item indices: for every source kind (``KIND_NAMES`` code) up to ``n`` of its items, spread
    evenly from its first to its last, so that each kind counts alike however many it has
    (the decoder scripts' ``--samples``).

    Args:
        kinds: (N,) the kind code of every item.
    """
    kinds = np.asarray(kinds)
    out: list[int] = []
    for code in range(len(KIND_NAMES)):
        items = np.nonzero(kinds == code)[0]
        if len(items):
            out += [int(items[j]) for j in np.linspace(0, len(items) - 1, min(int(n), len(items))).astype(int)]
    return out


def list_shards(root: str | Path, split: str) -> list[Path]:
    from autorig.errors import InputError

    d = Path(root) / split
    if not d.is_dir():
        raise InputError(f"dataset split folder not found: {d}")
    shards = sorted(d.glob("*.npz"))
    if not shards:
        raise InputError(f"no shards (*.npz) in {d}")
    return shards


class EpochSampler(Sampler[int]):
    """Deterministic per-epoch permutation, sharded over ranks, with a start offset.

    Like DistributedSampler (the index list is padded by wrap-around to a multiple of
    ``world_size``), but usable single-process too and able to skip the first
    ``start`` indices of this rank's share, which is how a mid-epoch resume lands on
    the exact next batch.
    """

    def __init__(self, n: int, seed: int = 0, rank: int = 0, world_size: int = 1, shuffle: bool = True):
        self.n, self.seed, self.rank, self.world, self.shuffle = n, int(seed), rank, world_size, shuffle
        self.epoch = 0
        self.start = 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = int(epoch), int(start)

    def _indices(self) -> list[int]:
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 100003 + self.epoch)
            idx = torch.randperm(self.n, generator=g).tolist()
        else:
            idx = list(range(self.n))
        per = math.ceil(self.n / self.world)
        idx = (idx * math.ceil(per * self.world / max(len(idx), 1)))[: per * self.world]
        return idx[self.rank::self.world]

    def __iter__(self) -> Iterator[int]:
        return iter(self._indices()[self.start:])

    def __len__(self) -> int:
        return max(math.ceil(self.n / self.world) - self.start, 0)


class _ShardDataset(Dataset):
    KEYS: tuple[str, ...] = ()

    def __init__(self, shards: list[Path], seed: int = 0, augment: bool = False, max_poses: int | None = None):
        self.seed, self.augment, self.epoch = int(seed), bool(augment), 0
        from autorig.data.dataset import joint_placed, source_kind

        self.index: list[tuple[int, int]] = []
        self.characters: list[str] = []
        self.kinds: list[int] = []  # per shard, an index into KIND_NAMES
        self.joint_masks: list[np.ndarray] = []  # per shard (22,) float32: 0 where a rule placed the joint
        for s, path in enumerate(shards):
            d = read_shard(path, self.KEYS + ("joints", "character", "source_kind", "joint_placed"))
            P = int(d["joints"].shape[0])
            if max_poses is not None:
                P = min(P, int(max_poses))
            self._keep(d, P, Path(path))
            self.characters.append(str(d["character"]) if "character" in d else Path(path).stem)
            kind = source_kind(d, self.characters[-1])
            self.kinds.append(KIND_NAMES.index(kind) if kind in KIND_NAMES else len(KIND_NAMES) - 1)
            self.joint_masks.append((~joint_placed(d)).astype(np.float32))
            self.index.extend((s, p) for p in range(P))

    def _keep(self, d: dict, P: int, path: Path) -> None:
        raise NotImplementedError

    def _read_predictions(self, predictions, predicted_shards) -> None:
        """Before ``super().__init__``: JointNet's joints {character: (P, 22, 3)} from ``predictions``
        (``scripts/predict_joints.py`` files: one path, or a list), made on ``predicted_shards``
        (default: all). Another dataset of the same characters (a further draw of poses) holds other
        poses under the same names, so its shards must not take those predictions.

        ``predicted_shards`` may also be one list of shards per file of ``predictions``: each file
        then serves its own shards alone, so two draws of the same characters each have theirs.
        Otherwise the files are merged, and no character may be in two of them."""
        files = [] if not predictions else (
            [predictions] if isinstance(predictions, (str, Path)) else list(predictions))
        # (shards it serves, or None for all; {character: (P, 22, 3)})
        self._pred_tables: list[tuple[set | None, dict]] = []
        per_file = (bool(files) and predicted_shards is not None and len(predicted_shards) == len(files)
                    and all(isinstance(x, (list, tuple)) for x in predicted_shards))
        if per_file:
            for f, shards in zip(files, predicted_shards):
                with np.load(f, allow_pickle=False) as z:
                    self._pred_tables.append(({Path(sh).resolve() for sh in shards}, {k: z[k] for k in z.files}))
            return
        merged: dict = {}
        for f in files:
            with np.load(f, allow_pickle=False) as z:
                twice = sorted(set(z.files) & set(merged))
                if twice:
                    raise ValueError(f"{f}: characters already predicted in another file: {', '.join(twice[:3])}"
                                     " (give one list of shards per file to keep draws of the same "
                                     "characters apart)")
                merged.update({k: z[k] for k in z.files})
        if files:
            served = None if predicted_shards is None else {Path(sh).resolve() for sh in predicted_shards}
            self._pred_tables.append((served, merged))

    def _predictions_of(self, d: dict, P: int, path: Path) -> np.ndarray | None:
        """In ``_keep``: this shard's (P, 22, 3) predictions, or None."""
        char = str(d["character"]) if "character" in d else None
        path = Path(path).resolve()
        for served, table in self._pred_tables:
            if (served is None or path in served) and char in table:
                return table[char][:P].astype(np.float64)
        return None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def kind_of(self, s: int) -> np.int64:
        return np.int64(self.kinds[s])

    def rng(self, i: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.epoch, int(i)])

    def __len__(self) -> int:
        return len(self.index)


def _yaw(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# ----------------------------------------------------------------------------- JointNet

def resample_grid(sdf: np.ndarray, resolution: int) -> np.ndarray:
    """Resample an (R,R,R) grid to (r,r,r) over the same cube (trilinear, cell-centred:
    with align_corners=False the cube's extent and origin are kept and the voxel size
    scales by R / r; for r = R/2 this is exactly a 2x2x2 average)."""
    import torch.nn.functional as F

    t = torch.from_numpy(np.ascontiguousarray(sdf, dtype=np.float32))[None, None]
    return F.interpolate(t, size=(resolution,) * 3, mode="trilinear", align_corners=False)[0, 0].numpy()


def shape_jitter(sdf: np.ndarray, jidx: np.ndarray, scales, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Stretch a grid's shape about the grid centre by per-axis ``scales`` and move its surface
    outwards by ``offset`` (world units; negative: inwards), with its joints.

    The stretched field is rescaled by the scales' geometric mean, so it stays a distance field to
    first order (exact for equal scales). Trilinear, edge values continued outside the grid (the
    grid's border is outside the body).

    Args:
        sdf: (R, R, R) signed distances, negative inside; jidx: (J, 3) joints in grid index
            coordinates (voxel centres at integers); scales: (3,) > 0.
    Returns:
        ((R, R, R) float32, (J, 3) float64).
    """
    from scipy.ndimage import affine_transform

    s = np.asarray(scales, dtype=np.float64).reshape(3)
    R = np.asarray(sdf.shape, dtype=np.float64)
    c = (R - 1.0) / 2.0
    # output index i reads input index c + (i - c) / s
    out = affine_transform(np.asarray(sdf, dtype=np.float32), 1.0 / s, offset=c - c / s, order=1,
                           mode="nearest", prefilter=False)
    out = out * np.float32(np.exp(np.log(s).mean())) - np.float32(offset)
    return out.astype(np.float32), c + (np.asarray(jidx, dtype=np.float64) - c) * s


class JointNetDataset(_ShardDataset):
    """Items: input (1,R,R,R) float32 in [-1,1]; sdf (R,R,R); joints (22,3) network frame;
    joints_hm (22,3) heatmap indices; origin (3,); voxel_size (); height () (= norm_scale)."""

    KEYS = ("sdf", "grid_origin", "voxel_size", "norm_scale")

    def __init__(self, shards, resolution: int, clip_voxels: float = 8.0, seed: int = 0, augment: bool = False,
                 flip_prob: float = 0.5, yaw90: bool = True, max_poses: int | None = None, canonical: bool = False,
                 facing_noise_deg: float = 0.0, shape_prob: float = 0.0, scale_std: float = 0.1,
                 offset_voxels: float = 1.0):
        self.resolution, self.clip_voxels = int(resolution), float(clip_voxels)
        # shape_prob: share of training grids given shape_jitter (per-axis log-scale std scale_std,
        # surface offset uniform within +-offset_voxels voxels)
        self.shape_prob, self.scale_std, self.offset_voxels = float(shape_prob), float(scale_std), float(offset_voxels)
        self.flip_prob, self.yaw90 = float(flip_prob), bool(yaw90)
        # canonical: every grid turned by the quarter turns that bring its skeleton's facing nearest +Z
        # (autorig.models.jointnet.canonical_turns_for; with augment, of a facing jittered by
        # facing_noise_deg), in place of random quarter turns; validation turns by the true facing.
        self.canonical, self.facing_noise_deg = bool(canonical), float(facing_noise_deg)
        self.sdf, self.joints, self.origin, self.vsize, self.height = [], [], [], [], []
        super().__init__(shards, seed, augment, max_poses)

    def _keep(self, d, P, path):
        self.sdf.append(np.ascontiguousarray(d["sdf"][:P]))
        self.joints.append(d["joints"][:P].astype(np.float64))
        self.origin.append(d["grid_origin"][:P].astype(np.float64))
        self.vsize.append(d["voxel_size"][:P].astype(np.float64))
        self.height.append(d["norm_scale"][:P].astype(np.float64))

    def __getitem__(self, i):
        from autorig.geometry.voxel import GridSpec

        from autorig.models.jointnet import canonical_turns_for, flip_sample, heatmap_spec, sdf_to_input, yaw90_sample

        s, p = self.index[i]
        sdf = self.sdf[s][p].astype(np.float32)
        origin, vs, R0 = self.origin[s][p], float(self.vsize[s][p]), sdf.shape[0]
        R = self.resolution
        if R0 != R:
            sdf = resample_grid(sdf, R)
            vs = vs * R0 / R
        spec = GridSpec(origin=origin, voxel_size=vs, resolution=R)
        joints = self.joints[s][p]
        mask = self.joint_masks[s]
        if self.augment or self.canonical:
            rng = self.rng(i) if self.augment else None
            jidx = np.asarray(spec.world_to_grid(joints), dtype=np.float64)
            if rng is not None and self.shape_prob > 0 and rng.random() < self.shape_prob:
                sdf, jidx = shape_jitter(sdf, jidx, np.exp(rng.normal(0.0, self.scale_std, 3)),
                                         float(rng.uniform(-1.0, 1.0)) * self.offset_voxels * vs)
            if self.canonical:
                sdf, jidx = yaw90_sample(sdf, jidx, canonical_turns_for(joints, rng, self.facing_noise_deg))
            if rng is not None and rng.random() < self.flip_prob:
                sdf, jidx = flip_sample(sdf, jidx)
                mask = mask[_FLIP]
            if rng is not None and self.yaw90 and not self.canonical:
                sdf, jidx = yaw90_sample(sdf, jidx, int(rng.integers(4)))
            joints = np.asarray(spec.grid_to_world(jidx), dtype=np.float64)
        hm = np.asarray(heatmap_spec(origin, vs, R).world_to_grid(joints), dtype=np.float32)
        return {
            "input": sdf_to_input(sdf, vs, self.clip_voxels)[None],
            "sdf": sdf.astype(np.float32),
            "joints": joints.astype(np.float32),
            "joints_hm": hm,
            "origin": origin.astype(np.float32),
            "voxel_size": np.float32(vs),
            "height": np.float32(self.height[s][p]),
            "joint_mask": mask,
            "kind": self.kind_of(s),
        }


# ----------------------------------------------------------------------------- RotNet

class RotNetDataset(_ShardDataset):
    """Items: joints_in (22,3) perturbed network-frame joints; joints (22,3) GT; rotations
    (22,3,3) GT global; height ()."""

    KEYS = ("rotations", "norm_scale")

    def __init__(self, shards, seed: int = 0, augment: bool = False, noise_std: float = 0.0,
                 flip_prob: float = 0.5, yaw: bool = True, predictions: str | Path | None = None,
                 prediction_prob: float = 0.5, max_poses: int | None = None, predicted_shards=None):
        """``predictions``, ``predicted_shards``: JointNet's joints and the shards they were made on
        (:meth:`_ShardDataset._read_predictions`)."""
        self.noise_std, self.flip_prob, self.yaw = float(noise_std), float(flip_prob), bool(yaw)
        self.joints, self.rot, self.height, self.pred = [], [], [], []
        self.prediction_prob = float(prediction_prob)
        self._read_predictions(predictions, predicted_shards)
        super().__init__(shards, seed, augment, max_poses)

    def _keep(self, d, P, path):
        self.joints.append(d["joints"][:P].astype(np.float64))
        self.rot.append(d["rotations"][:P].astype(np.float64))
        self.height.append(d["norm_scale"][:P].astype(np.float64))
        self.pred.append(self._predictions_of(d, P, path))

    def __getitem__(self, i):
        s, p = self.index[i]
        j, R, h = self.joints[s][p].copy(), self.rot[s][p].copy(), float(self.height[s][p])
        jin = j.copy()
        mask = self.joint_masks[s]
        rng = self.rng(i)
        if not self.augment and self.noise_std > 0:
            # evaluation: a fixed noise level, deterministic per sample (rng does not use the epoch here)
            jin = j + np.random.default_rng([self.seed, int(i)]).normal(0.0, self.noise_std * h, size=j.shape)
        if self.augment:
            pred = self.pred[s][p] if self.pred[s] is not None else None
            if pred is not None and rng.random() < self.prediction_prob:
                jin = pred.copy()  # JointNet's real error, in the same frame as the GT
            elif self.noise_std > 0:
                sigma = rng.uniform(0.0, self.noise_std) * h
                jin = j + rng.normal(0.0, sigma, size=j.shape)
            if rng.random() < self.flip_prob:
                j, jin = (j @ _MIRROR)[_FLIP], (jin @ _MIRROR)[_FLIP]
                R = (_MIRROR @ R @ _MIRROR)[_FLIP]
                mask = mask[_FLIP]
            if self.yaw:
                Y = _yaw(rng.uniform(0.0, 2 * math.pi))
                j, jin = j @ Y.T, jin @ Y.T
                R = Y @ R
        return {"joints_in": jin.astype(np.float32), "joints": j.astype(np.float32),
                "rotations": R.astype(np.float32), "height": np.float32(h), "joint_mask": mask,
                "kind": self.kind_of(s)}


# ----------------------------------------------------------------------------- RefineNet

class RefineNetDataset(_ShardDataset):
    """Items: values (R,R,R) network input (clipped SDF); origin (3,); voxel_size (); joints_in (22,3)
    the decoded joints (JointNet's predictions where given, else the GT with noise); joints (22,3) GT;
    height ().

    ``predictions``, ``predicted_shards``: JointNet's joints and the shards they were made on
    (:meth:`_ShardDataset._read_predictions`; other shards of the same characters take the noise).
    Training augmentation: the mirror (grid, joints and side labels) and a jitter of the decoded joints.
    Without augmentation (validation) the predictions are used as they are and every pose must have one."""

    KEYS = ("sdf", "grid_origin", "voxel_size", "norm_scale")

    def __init__(self, shards, seed: int = 0, augment: bool = False, predictions: str | Path | None = None,
                 predicted_shards=None, prediction_prob: float = 0.8, noise_std: float = 0.03,
                 jitter_std: float = 0.005, flip_prob: float = 0.5, clip_voxels: float = 8.0,
                 max_poses: int | None = None):
        self.prediction_prob, self.noise_std = float(prediction_prob), float(noise_std)
        self.jitter_std, self.flip_prob, self.clip_voxels = float(jitter_std), float(flip_prob), float(clip_voxels)
        self.sdf, self.origin, self.vs, self.joints, self.height, self.pred = [], [], [], [], [], []
        self._read_predictions(predictions, predicted_shards)
        super().__init__(shards, seed, augment, max_poses)
        if not self.augment and any(p is None for p in self.pred):
            missing = [c for c, p in zip(self.characters, self.pred) if p is None]
            raise ValueError(f"RefineNet validation needs predictions for every character; missing: "
                             f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")

    def _keep(self, d, P, path):
        self.sdf.append(d["sdf"][:P].astype(np.float16))   # (P, R, R, R): half the memory, as stored
        self.origin.append(d["grid_origin"][:P].astype(np.float64))
        self.vs.append(d["voxel_size"][:P].astype(np.float64))
        self.joints.append(d["joints"][:P].astype(np.float64))
        self.height.append(d["norm_scale"][:P].astype(np.float64))
        self.pred.append(self._predictions_of(d, P, path))

    def __getitem__(self, i):
        s, p = self.index[i]
        sdf, origin, vs = self.sdf[s][p].astype(np.float32), self.origin[s][p].copy(), float(self.vs[s][p])
        j, h, mask = self.joints[s][p].copy(), float(self.height[s][p]), self.joint_masks[s]
        pred = self.pred[s][p] if self.pred[s] is not None else None
        if not self.augment:
            jin = pred.copy()
        else:
            rng = self.rng(i)
            if pred is not None and rng.random() < self.prediction_prob:
                jin = pred + rng.normal(0.0, self.jitter_std * h, size=j.shape)
            else:
                jin = j + rng.normal(0.0, rng.uniform(0.0, self.noise_std) * h, size=j.shape)
            if rng.random() < self.flip_prob:
                # x -> -x: the grid flips along its first axis and its corner moves to -(origin + side)
                R = sdf.shape[0]
                sdf = np.ascontiguousarray(sdf[::-1])
                origin[0] = -origin[0] - R * vs
                j, jin = (j @ _MIRROR)[_FLIP], (jin @ _MIRROR)[_FLIP]
                mask = mask[_FLIP]
        values = np.clip(sdf / (vs * self.clip_voxels), -1.0, 1.0).astype(np.float32)
        return {"values": values, "origin": origin.astype(np.float32), "voxel_size": np.float32(vs),
                "joints_in": jin.astype(np.float32), "joints": j.astype(np.float32), "height": np.float32(h),
                "joint_mask": mask, "kind": self.kind_of(s)}


class FrontNetDataset(RefineNetDataset):
    """RefineNet's items (:class:`RefineNetDataset`) with ``front`` (): 1 when the side labels of
    ``joints_in`` face the way the true skeleton faces (:func:`autorig.models.jointnet.facing_of_joints`,
    about the vertical), else 0. A decoded skeleton read from behind has its labels the wrong way
    round, so training swaps them (:func:`autorig.models.frontnet.swap_sides`) with probability
    ``swap_prob``; the label follows the truth, so a prediction already named the wrong way round is a
    back sample, and swapped a front one. Validation (no augmentation) swaps nothing: the trainer
    scores each prediction against its own swap."""

    def __init__(self, shards, swap_prob: float = 0.5, **kw):
        self.swap_prob = float(swap_prob)
        super().__init__(shards, **kw)

    def __getitem__(self, i):
        from autorig.models.jointnet import facing_of_joints

        item = super().__getitem__(i)
        jin = item["joints_in"]
        if self.augment and np.random.default_rng([self.seed, self.epoch, int(i), 1]).random() < self.swap_prob:
            jin, item["joint_mask"] = jin[_FLIP], item["joint_mask"][_FLIP]
        f_in, f_gt = facing_of_joints(jin), facing_of_joints(item["joints"])
        item["joints_in"] = np.ascontiguousarray(jin)
        item["front"] = np.float32(f_in[0] * f_gt[0] + f_in[2] * f_gt[2] > 0)
        return item


# ----------------------------------------------------------------------------- SkinNet

class SkinNetDataset(_ShardDataset):
    """Items (for :func:`autorig.models.skinnet.collate_graphs`): x (V,55) features;
    mesh_nbr, knn_nbr (V,D) local neighbour tables; v_weights (V,22) GT; height ()."""

    KEYS = ("verts", "edges", "weights", "bone_dist", "norm_scale", "grid_origin", "voxel_size")

    def __init__(self, shards, knn: int = 8, tau: float = 0.02, seed: int = 0, augment: bool = False,
                 flip_prob: float = 0.5, yaw: bool = True, perturb_prob: float = 0.0, perturb_std: float = 0.02,
                 max_poses: int | None = None, predicted_features: str | Path | None = None,
                 prediction_prob: float = 0.5, predicted_shards=None):
        """``predicted_features``: ``scripts/predicted_features.py``'s folder (JointNet's joints and
        the bone distances from them, per character) made on one dataset's split;
        ``predicted_shards``: the shard paths it was made on (default: all). A further draw of the
        same characters holds other poses under the same names, so its shards must not take them."""
        self.knn, self.tau = int(knn), float(tau)
        self._features = Path(predicted_features) if predicted_features else None
        self._predicted = None if predicted_shards is None else {Path(p).resolve() for p in predicted_shards}
        if self._features is not None and not self._features.is_dir():
            from autorig.errors import InputError

            raise InputError(f"predicted features folder not found: {self._features}")
        self.prediction_prob = float(prediction_prob)
        self.pred_joints, self.pred_bd = [], []
        self.flip_prob, self.yaw = float(flip_prob), bool(yaw)
        self.perturb_prob, self.perturb_std = float(perturb_prob), float(perturb_std)
        self.verts, self.edges, self.weights, self.bd, self.joints, self.height = [], [], [], [], [], []
        self.sdf, self.origin, self.vsize = [], [], []
        if self.perturb_prob > 0:
            self.KEYS = self.KEYS + ("sdf",)
        super().__init__(shards, seed, augment, max_poses)

    def _keep(self, d, P, path):
        self.verts.append(d["verts"][:P].astype(np.float32))
        self.edges.append(d["edges"].astype(np.int64))
        self.weights.append(d["weights"].astype(np.float32))
        self.bd.append(np.ascontiguousarray(d["bone_dist"][:P]))
        self.joints.append(d["joints"][:P].astype(np.float64))
        self.height.append(d["norm_scale"][:P].astype(np.float64))
        keep_sdf = self.perturb_prob > 0
        self.sdf.append(np.ascontiguousarray(d["sdf"][:P]) if keep_sdf else None)
        self.origin.append(d["grid_origin"][:P].astype(np.float64))
        self.vsize.append(d["voxel_size"][:P].astype(np.float64))
        pj = pb = None
        if (self._features is not None and "character" in d
                and (self._predicted is None or Path(path).resolve() in self._predicted)):
            f = predicted_feature_path(self._features, str(d["character"]))
            if f.exists():
                with np.load(f, allow_pickle=False) as z:
                    pj, pb = z["joints"][:P].astype(np.float64), np.ascontiguousarray(z["bone_dist"][:P])
                if pb.shape != self.bd[-1].shape:
                    from autorig.errors import InputError

                    raise InputError(f"{f}: bone distances {pb.shape} do not match the shard's "
                                     f"{self.bd[-1].shape}; rerun scripts/predicted_features.py")
        self.pred_joints.append(pj)
        self.pred_bd.append(pb)

    def bone_distances_from(self, s: int, p: int, joints: np.ndarray) -> np.ndarray:
        """Bone distances of pose (s, p) recomputed from other joints (e.g. predicted)."""
        from autorig.geometry.geodesic import bone_distances
        from autorig.geometry.voxel import GridSpec, SDFGrid

        sdf = self.sdf[s][p] if self.sdf[s] is not None else None
        if sdf is None:
            raise RuntimeError("SkinNetDataset was built without SDFs (perturb_prob=0)")
        spec = GridSpec(origin=self.origin[s][p], voxel_size=float(self.vsize[s][p]), resolution=sdf.shape[0])
        grid = SDFGrid(values=sdf.astype(np.float32), spec=spec)
        return np.asarray(bone_distances(self.verts[s][p].astype(np.float64), grid, joints), dtype=np.float32)

    def __getitem__(self, i):
        from autorig.models.skinnet import knn_neighbours, mesh_neighbours, vertex_features

        s, p = self.index[i]
        v = self.verts[s][p].astype(np.float64)
        bd = self.bd[s][p].astype(np.float32)
        j = self.joints[s][p].copy()
        w = self.weights[s]
        mask = self.joint_masks[s]
        rng = self.rng(i)
        # Perturbed joints apply with or without augmentation: a validation set built with
        # perturb_prob=1 measures SkinNet on features from imperfect (predicted-like) joints.
        # JointNet's own joints and the bone distances measured from them: SkinNet's input at
        # inference (the targets stay the ground-truth weights). In training with probability
        # prediction_prob; a validation set built with prediction_prob=1 measures SkinNet on them.
        if (self.pred_joints[s] is not None and (self.augment or self.prediction_prob >= 1.0)
                and rng.random() < self.prediction_prob):
            j, bd = self.pred_joints[s][p].copy(), self.pred_bd[s][p].astype(np.float32)
        elif self.perturb_prob > 0 and rng.random() < self.perturb_prob:
            j = j + rng.normal(0.0, self.perturb_std * float(self.height[s][p]), size=j.shape)
            bd = self.bone_distances_from(s, p, j)
        if self.augment:
            if rng.random() < self.flip_prob:
                v, j = v @ _MIRROR, (j @ _MIRROR)[_FLIP]
                bd, w = bd[:, _BONE_FLIP], w[:, _FLIP]
                mask = mask[_FLIP]
            if self.yaw:
                Y = _yaw(rng.uniform(0.0, 2 * math.pi))
                v, j = v @ Y.T, j @ Y.T
        return {
            "x": vertex_features(v, bd, j, self.tau),
            "mesh_nbr": mesh_neighbours(self.edges[s], len(v)),
            "knn_nbr": knn_neighbours(v, self.knn),
            "v_weights": np.ascontiguousarray(w, dtype=np.float32),
            "height": np.float32(self.height[s][p]),
            "joint_mask": mask,
            "kind": self.kind_of(s),
        }


def collate_dense(items: list[dict]) -> dict:
    return {k: torch.stack([torch.as_tensor(np.asarray(it[k])) for it in items]) for k in items[0]}
