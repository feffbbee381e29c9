"""Reading dataset folders written by :mod:`autorig.data.build` (format: docs/DESIGN.md).

The torch ``Dataset``s for the three networks live in :mod:`autorig.train.datasets`;
this module is the reference reader they build on.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

SPLITS = ("train", "val", "test")

#: Keys every shard carries (docs/DESIGN.md).
SHARD_KEYS = (
    "faces", "edges", "weights", "rest_verts", "rest_joints", "verts", "joints", "rotations", "sdf",
    "grid_origin", "voxel_size", "bone_dist", "norm_scale", "norm_offset", "char_height", "character",
    "clips", "frames", "stylised",
)


#: Optional keys (shards written before them read as: kind from the id, nothing placed).
OPTIONAL_KEYS = ("source_kind", "joint_placed")

#: Source kinds validation and evaluation report as separate rows.
SOURCE_KINDS = ("anny", "real")


def source_kind(shard: dict, character: str | None = None) -> str:
    """``anny`` or ``real`` (artist-made): the shard's ``source_kind``, else from the character
    id's prefix for older shards (``anny_`` -> anny, ``rig_`` / ``mixamo_`` -> real), else ``unknown``."""
    if "source_kind" in shard:
        return str(shard["source_kind"])
    cid = character if character is not None else (str(shard["character"]) if "character" in shard else "")
    if cid.startswith("anny_"):
        return "anny"
    if cid.startswith(("rig_", "mixamo_")):
        return "real"
    return "unknown"


def joint_placed(shard: dict) -> np.ndarray:
    """(22,) bool: joints a rule placed (left out of losses and metrics); all False for older shards."""
    from autorig.skeleton import NUM_JOINTS

    if "joint_placed" in shard:
        return np.asarray(shard["joint_placed"], dtype=bool).reshape(NUM_JOINTS)
    return np.zeros(NUM_JOINTS, dtype=bool)


def load_shard(path: str | Path, keys: tuple[str, ...] | list[str] | None = None) -> dict[str, np.ndarray]:
    """All arrays of one shard (or only ``keys``), never unpickling.

    Scalars (``character``, ``stylised``, ``char_height``) come back as 0-d arrays.
    """
    with np.load(path, allow_pickle=False) as z:
        names = z.files if keys is None else [k for k in keys if k in z.files]
        return {k: z[k] for k in names}


def list_shards(root: str | Path, split: str) -> list[Path]:
    """Shard paths of one split, sorted by name (empty when the split folder is absent)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    d = Path(root) / split
    return sorted(d.glob("*.npz")) if d.is_dir() else []


def load_manifest(root: str | Path) -> dict:
    return json.loads((Path(root) / "manifest.json").read_text())


class SampleIndex:
    """Flat index of the (shard, pose) pairs of a split.

    ``index[i] -> (shard path, pose index)``. Pose counts are read from each shard's
    ``frames`` member only (small), not the whole shard.
    """

    def __init__(self, root: str | Path, split: str):
        self.root = Path(root)
        self.split = split
        self.shards = list_shards(root, split)
        self.pairs: list[tuple[Path, int]] = []
        for p in self.shards:
            with np.load(p, allow_pickle=False) as z:
                P = int(z["frames"].shape[0])
            self.pairs.extend((p, k) for k in range(P))

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int) -> tuple[Path, int]:
        return self.pairs[i]

    def __iter__(self):
        return iter(self.pairs)

    def sample(self, i: int) -> dict[str, np.ndarray]:
        """The per-pose arrays of sample ``i`` plus the per-character ones."""
        path, k = self.pairs[i]
        d = load_shard(path)
        per_pose = ("verts", "joints", "rotations", "sdf", "grid_origin", "voxel_size", "bone_dist",
                    "norm_scale", "norm_offset", "clips", "frames")
        return {key: (v[k] if key in per_pose else v) for key, v in d.items()}
