"""The dataset builder: characters x poses -> one shard per character (docs/DESIGN.md).

Per character (one task, one process):

1. make the bind-pose character (anny phenotype, rigged file or Mixamo-layout
   character; optionally stylised), from a seed derived from ``(seed, index)``;
2. decimate it once to ``mesh.max_vertices`` and transfer the weights from the full
   mesh (closest surface point, barycentric), so every pose shares one topology;
3. draw P poses from the pose sources of the character's split (retargeted mocap
   clips and the random sampler), add a random yaw about Y (and an optional small
   tilt), compute global rotations and posed joints with FK;
4. pose the decimated mesh with LBS on its transferred weights -- the same weights
   the shard stores, so ``verts``, ``rest_verts``, ``weights`` and ``rotations`` are
   exactly consistent under :func:`autorig.geometry.kinematics.lbs`;
5. normalise into the network frame, compute the SDF and the volumetric geodesic
   bone distances from the ground-truth joints;
6. write the shard atomically (temp name, then ``os.replace``) with fixed zip
   timestamps, so the same seed gives byte-identical files.

Splits are by character (a stable hash, or a fixed list by design for rigged files:
:func:`plan_sources`) and by motion clip (the pose sources split clips by id); the
manifest records both.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autorig.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS

SPLITS = ("train", "val", "test")
#: Version of what the builder writes, in the manifest (``builder_version``) and in each shard's
#: summary (``builder``). 2: rigged meshes are welded before decimation (``mesh_ops.decimate``,
#: ``load_rigged_character``); version-1 builders decimated flat-shaded game meshes unwelded and
#: lost their limbs. Summaries written before the key existed are version 2 when they record
#: ``joints_inside`` (added just after the fix), else 1 (see :func:`_stale`).
BUILDER_VERSION = 2
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)

DEFAULT_CONFIG: dict[str, Any] = {
    "name": "custom",
    "seed": 0,
    "workers": 2,
    "characters": {
        # Each source: {kind: anny, count: N} | {kind: rigged, root: DIR, copies: 1}
        #            | {kind: mixamo_layout, root: DIR}
        "sources": [{"kind": "anny", "count": 6}],
        "stylised_fraction": 0.5,
        "split_fractions": {"train": 0.8, "val": 0.1, "test": 0.1},
    },
    "poses": {
        "per_character": 3,
        "mocap_fraction": 0.5,
        "bvh_roots": [],
        "yaw": True,
        "tilt_prob": 0.3,
        "tilt_deg": 10.0,
    },
    "mesh": {"max_vertices": 8000},
    "sdf": {"resolution": 64},
}


# --------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------


def _deep_update(base: dict, upd: dict) -> dict:
    out = dict(base)
    for k, v in upd.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_update(out[k], v)
        else:
            out[k] = v
    return out


def _parse_value(text: str) -> Any:
    import yaml

    return yaml.safe_load(text)


def apply_overrides(cfg: dict, overrides: list[str]) -> dict:
    """``key.sub=value`` overrides (values parsed as YAML)."""
    cfg = json.loads(json.dumps(cfg))
    for ov in overrides:
        if "=" not in ov:
            raise ValueError(f"override {ov!r} is not key=value")
        key, val = ov.split("=", 1)
        parts = key.strip().split(".")
        d = cfg
        for p in parts[:-1]:
            if p.isdigit() and isinstance(d, list):
                d = d[int(p)]
                continue
            if p not in d or not isinstance(d[p], (dict, list)):
                d[p] = {}
            d = d[p]
        last = parts[-1]
        if isinstance(d, list) and last.isdigit():
            d[int(last)] = _parse_value(val)
        else:
            d[last] = _parse_value(val)
    return cfg


def load_config(path: str | Path | None, overrides: list[str] | None = None) -> dict:
    """Defaults, updated by the YAML file, updated by ``key=value`` overrides.

    Relative paths in ``characters.sources[].root`` and ``poses.bvh_roots`` are
    resolved against the config file's folder.
    """
    import yaml

    cfg = json.loads(json.dumps(DEFAULT_CONFIG))
    base = Path.cwd()
    if path is not None:
        path = Path(path)
        data = yaml.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a data config must be a YAML mapping")
        cfg = _deep_update(cfg, data)
        base = path.resolve().parent
    cfg = apply_overrides(cfg, overrides or [])
    cfg["_base_dir"] = str(base)
    return cfg


def _resolve(base: str, p: str) -> Path:
    q = Path(os.path.expandvars(os.path.expanduser(str(p))))
    return q if q.is_absolute() else (Path(base) / q).resolve()


# --------------------------------------------------------------------------------------
# Deterministic shard files
# --------------------------------------------------------------------------------------


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an ``.npz`` atomically and byte-reproducibly.

    ``np.savez_compressed`` stamps each member with the current time, so two
    identical builds differ in bytes. This writes the same format (one ``.npy`` per
    key, deflated) with a fixed member date and permissions, to a temporary name in
    the same folder, then renames it into place.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
            for key, value in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(value), allow_pickle=False)
                info = zipfile.ZipInfo(key + ".npy", date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                info.create_system = 3
                zf.writestr(info, buf.getvalue(), compress_type=zipfile.ZIP_DEFLATED, compresslevel=6)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def content_hash(root: str | Path) -> str:
    """sha256 over the shards' relative paths and bytes, in sorted order."""
    root = Path(root)
    h = hashlib.sha256()
    for split in SPLITS:
        for p in sorted((root / split).glob("*.npz")):
            h.update(f"{split}/{p.name}\n".encode())
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------------------
# Planning: which characters, which split
# --------------------------------------------------------------------------------------


@dataclass
class CharacterTask:
    index: int
    id: str
    kind: str  # anny | rigged | mixamo_layout
    split: str
    stylise: bool
    path: str | None = None
    name: str | None = None
    licence: str | None = None
    poses: int | None = None  # None: poses.per_character
    design: str | None = None  # the split unit: copies and variants of one design share a split
    rel_path: str | None = None  # a rigged file's path inside its root (the split list's key)

    @property
    def source_kind(self) -> str:
        return source_kind_of(self.kind)


def source_kind_of(kind: str) -> str:
    """``anny`` for parametric bodies, ``real`` for artist-made characters (rigged files and
    the paper's Mixamo release): validation and evaluation report the two as separate rows."""
    return "anny" if kind == "anny" else "real"


def _unit_hash(seed: int, salt: str, key: str) -> float:
    """A stable number in [0, 1) from (seed, salt, key): SHA-256, not Python's hash()."""
    h = hashlib.sha256(f"{int(seed)}\x00{salt}\x00{key}".encode()).digest()
    return int.from_bytes(h[:8], "big") / 2.0**64


def _assign_splits(keys: list[str], seed: int, fractions: dict[str, float]) -> list[str]:
    """Split per character key by a stable hash, so adding characters never moves one.

    Each key's hash is cut by the fractions (test, then val, then train). With three or
    more characters, a split with a positive fraction that came out empty takes the
    train character whose hash is nearest to its range, so tiny sets still have all three.
    """
    f_test = float(fractions.get("test", 0.0))
    f_val = float(fractions.get("val", 0.0))
    total = f_test + f_val + float(fractions.get("train", 0.0))
    if total <= 0:
        raise ValueError(f"characters.split_fractions must not all be zero: {fractions}")
    f_test, f_val = f_test / total, f_val / total
    u = [_unit_hash(seed, "split", k) for k in keys]
    out = ["test" if x < f_test else "val" if x < f_test + f_val else "train" for x in u]
    if len(keys) >= 3:
        for name, centre, frac in (("test", f_test / 2, f_test), ("val", f_test + f_val / 2, f_val)):
            if frac > 0 and name not in out:
                cand = [i for i, s in enumerate(out) if s == "train"]
                if cand:
                    out[min(cand, key=lambda i: abs(u[i] - centre))] = name
    return out


def read_split_list(path: str | Path) -> dict[str, tuple[str, str]]:
    """A fixed character split list (configs/data/real_characters.yaml):
    ``{relative file path: (split, design)}``.

    The file holds ``designs: {design: {split: train|val|test, files: [relative paths]}}``;
    every file of a design (copies, remodels, outfit variants) gets the design's split.
    """
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    designs = data.get("designs") if isinstance(data, dict) else None
    if not isinstance(designs, dict):
        raise ValueError(f"{path}: a split list needs a 'designs' mapping")
    out: dict[str, tuple[str, str]] = {}
    for name, d in designs.items():
        split = (d or {}).get("split")
        if split not in SPLITS:
            raise ValueError(f"{path}: design {name!r} has split {split!r}, not one of {SPLITS}")
        for f in d.get("files") or []:
            f = str(f).replace("\\", "/")
            if f in out and out[f][0] != split:
                raise ValueError(f"{path}: {f} is listed in two designs with different splits")
            out[f] = (split, str(name))
    return out


def _rigged_id(rel: Path) -> str:
    """``rig_<path inside the root, without suffix, '/' as '__'>`` (a file directly in its
    root keeps the old ``rig_<stem>``; packs reuse file names, e.g. two ``Barbarian.glb``)."""
    import re

    parts = list(rel.with_suffix("").parts)
    return "rig_" + "__".join(re.sub(r"[^A-Za-z0-9_-]+", "_", p).strip("_") or "x" for p in parts)


def _source_roots(src: dict, base: str) -> list[Path]:
    roots = list(src.get("roots") or [])
    if src.get("root") is not None:
        roots.insert(0, src["root"])
    if not roots:
        raise ValueError(f"character source {src.get('kind')!r} needs 'root' or 'roots'")
    return [_resolve(base, r) for r in roots]


def plan_sources(cfg: dict) -> tuple[list["CharacterTask"], list[dict]]:
    """The seed-determined character tasks and, per ``characters.sources`` entry, what it
    contributed (for the manifest): roots found and missing, files, pose count, split list use.

    Sources:

    * ``{kind: anny, count: N}``
    * ``{kind: rigged, root: DIR | roots: [DIR, ...], copies: 1, licence: ..., share: S,
      poses: N, split_list: FILE, optional: false}``
    * ``{kind: mixamo_layout, root: DIR, optional: false}``

    A root that does not exist is an error, unless the source says ``optional: true``: then
    it is skipped, reported on stderr and listed under ``missing_roots`` in the manifest.

    Poses per character: ``poses`` when given; else, for a source with ``share: S``
    (0 <= S < 1), chosen so the source's samples are the fraction S of all samples:
    with A the samples of the sources without a share and n the source's characters
    (files x copies), ``poses = max(1, round(S / (1 - sum of shares) * A / n))``;
    else ``poses.per_character``. The share is of planned characters: files that fail
    to load lower it, and the manifest reports the share actually built.

    Splits: a rigged file listed in the source's ``split_list`` (relative path inside its
    root) gets the split of its design; any other character (and every anny body) is
    split by a stable hash of its design key (``_assign_splits``); copies of a file share
    its split.
    """
    from autorig.data.characters import find_rigged_files, licence_for

    ccfg = cfg["characters"]
    base = cfg.get("_base_dir", ".")
    per_char = int(cfg["poses"]["per_character"])
    raw: list[dict] = []
    info: list[dict] = []
    for si, src in enumerate(ccfg["sources"]):
        kind = src["kind"]
        rep: dict[str, Any] = {"source": si, "kind": kind, "source_kind": source_kind_of(kind)}
        info.append(rep)
        optional = bool(src.get("optional", False))
        if kind == "anny":
            for k in range(int(src.get("count", 0))):
                raw.append({"kind": "anny", "id": f"anny_{k:05d}", "source": si})
        elif kind == "rigged":
            roots = _source_roots(src, base)
            rep.update(roots=[str(r) for r in roots], missing_roots=[], files=0, unlisted=[])
            listed: dict[str, tuple[str, str]] = {}
            if src.get("split_list"):
                sl = _resolve(base, src["split_list"])
                if not sl.is_file():
                    raise FileNotFoundError(f"characters.sources.{si}.split_list not found: {sl}")
                listed = read_split_list(sl)
                rep["split_list"] = str(sl)
            copies = int(src.get("copies", 1))
            for root in roots:
                if not root.is_dir():
                    if not optional:
                        raise FileNotFoundError(f"characters.sources.{si}: rigged root not found: {root} "
                                                "(mark the source 'optional: true' to build without it)")
                    rep["missing_roots"].append(str(root))
                    continue
                for p in find_rigged_files(root):
                    rel = p.relative_to(root)
                    key = rel.as_posix()
                    fixed = listed.get(key)
                    if listed and fixed is None:
                        rep["unlisted"].append(key)
                    rep["files"] += 1
                    lic = src.get("licence") or licence_for(p)
                    for c in range(copies):
                        suffix = "" if c == 0 else f"_v{c}"
                        raw.append({"kind": "rigged", "id": _rigged_id(rel) + suffix, "path": str(p),
                                    "rel_path": key, "licence": lic, "copy": c, "source": si,
                                    "design": fixed[1] if fixed else str(p), "fixed_split": fixed[0] if fixed else None})
        elif kind == "mixamo_layout":
            from autorig.data.mixamo_layout import list_layout_characters

            root = _resolve(base, src["root"])
            rep.update(roots=[str(root)], missing_roots=[])
            if not root.is_dir():
                if not optional:
                    raise FileNotFoundError(f"characters.sources.{si}: mixamo_layout root not found: {root} "
                                            "(mark the source 'optional: true' to build without it)")
                rep["missing_roots"].append(str(root))
                continue
            for name in list_layout_characters(root):
                raw.append({"kind": "mixamo_layout", "id": f"mixamo_{name}", "path": str(root), "name": name,
                            "source": si, "licence": src.get("licence", "Mixamo (Adobe) terms; paper release")})
        else:
            raise ValueError(f"unknown character source kind {kind!r}")
    ids = [r["id"] for r in raw]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"two characters would get the same id {dup[:5]}: give the sources distinct files")

    # Poses per character, per source (the share formula in the docstring).
    n_of = {si: sum(1 for r in raw if r["source"] == si) for si in range(len(info))}
    shares = {si: float(s["share"]) for si, s in enumerate(ccfg["sources"]) if s.get("share") is not None}
    if any(not 0.0 <= v < 1.0 for v in shares.values()) or sum(shares.values()) >= 1.0:
        raise ValueError(f"characters.sources[].share must be in [0, 1) and sum below 1, got {shares}")
    fixed_poses = {si: (int(s["poses"]) if s.get("poses") is not None else None if si in shares else per_char)
                   for si, s in enumerate(ccfg["sources"])}
    base_samples = sum(n_of[si] * p for si, p in fixed_poses.items() if si not in shares and p is not None)
    if base_samples == 0 and any(n_of[si] and fixed_poses[si] is None for si in shares):
        raise ValueError("characters.sources[].share is a share of the other sources' samples, and they have none "
                         "(give the source 'poses: N' instead)")
    for si, sh in shares.items():
        if fixed_poses[si] is None:
            fixed_poses[si] = max(1, int(round(sh / (1.0 - sum(shares.values())) * base_samples / n_of[si]))) \
                if n_of[si] else 0
    for si, rep in enumerate(info):
        rep.update(characters=n_of[si], poses_per_character=fixed_poses[si],
                   planned_samples=n_of[si] * (fixed_poses[si] or 0))
        if si in shares:
            rep["share"] = shares[si]

    seed = int(cfg["seed"])
    # Copies of one rigged file (and variants of a listed design) are one underlying
    # character: they share a split.
    design_keys = [r.get("design") or r["id"] for r in raw]
    fixed_of = {design_keys[i]: r["fixed_split"] for i, r in enumerate(raw) if r.get("fixed_split")}
    hashed = sorted({k for k in design_keys if k not in fixed_of})
    split_of_key = dict(zip(hashed, _assign_splits(hashed, seed, ccfg.get("split_fractions", {})))) if hashed else {}
    split_of_key.update(fixed_of)
    frac = float(ccfg.get("stylised_fraction", 0.0))
    # The stylised ones: the round(frac * n) characters with the lowest hash of their id,
    # an exact fraction that is stable for the characters already planned; extra copies
    # of a rigged file are stylised variants by construction.
    rank = sorted(range(len(raw)), key=lambda i: _unit_hash(seed, "stylise", raw[i]["id"]))
    chosen = set(rank[: int(round(frac * len(raw)))])
    tasks = []
    for i, r in enumerate(raw):
        # A source can opt out (``stylise: false``): real characters already have game
        # proportions, and the augment section gives them shells and sheets.
        sty = (i in chosen and bool(ccfg["sources"][r["source"]].get("stylise", True))) or (r.get("copy", 0) > 0)
        # None: the source takes poses.per_character (so plans of older configs are unchanged)
        poses = fixed_poses[r["source"]] if r["source"] in shares or ccfg["sources"][r["source"]].get("poses") \
            is not None else None
        tasks.append(CharacterTask(index=i, id=r["id"], kind=r["kind"], split=split_of_key[design_keys[i]],
                                   stylise=bool(sty), path=r.get("path"), name=r.get("name"),
                                   licence=r.get("licence"), poses=poses,
                                   design=r.get("design") if r.get("fixed_split") else None,
                                   rel_path=r.get("rel_path")))
    return tasks, info


def plan_characters(cfg: dict) -> list[CharacterTask]:
    """The full, seed-determined list of character tasks (:func:`plan_sources`)."""
    return plan_sources(cfg)[0]


# --------------------------------------------------------------------------------------
# Worker
# --------------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _init_worker(cfg: dict) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER["cfg"] = cfg
    _WORKER["pose_sources"] = {}
    if any(s["kind"] == "anny" for s in cfg["characters"]["sources"]):
        from autorig.data.characters import AnnySource

        src = AnnySource()
        src._prepare()
        _WORKER["anny"] = src


def make_task_character(task: CharacterTask, rng: np.random.Generator):
    """The bind-pose :class:`~autorig.data.characters.Character` of a task."""
    from autorig.data.characters import AnnySource, load_rigged_character
    from autorig.data.stylise import stylise

    if task.kind == "anny":
        src = _WORKER.get("anny") or AnnySource()
        _WORKER["anny"] = src
        char = src.random_character(rng, task.id)
    elif task.kind == "rigged":
        char = load_rigged_character(task.path, char_id=task.id, licence=task.licence or "unknown")
    elif task.kind == "mixamo_layout":
        from autorig.data.mixamo_layout import load_layout_character

        char = load_layout_character(task.path, task.name, char_id=task.id)
        char = char.replace(licence=task.licence or char.licence)
    else:
        raise ValueError(task.kind)
    if task.stylise:
        char = stylise(char, rng)
    return char


def _clip_fractions(cfg: dict) -> dict[str, float]:
    from autorig.data.poses import DEFAULT_FRACTIONS

    return dict(cfg["poses"].get("clip_split_fractions") or DEFAULT_FRACTIONS)


def _bvh_source(cfg: dict):
    """The worker's one mocap source (reading and retargeting every BVH once per process).

    Configured roots that do not exist are left out, and named in a warning and in the
    manifest (``pose_sources.bvh_roots_missing``): the poses they would have given come
    from the random sampler instead, so a dataset built without them is a different one.
    """
    pc = cfg["poses"]
    base = cfg.get("_base_dir", ".")
    roots = [_resolve(base, r) for r in (pc.get("bvh_roots") or [])]
    opts = (float(pc.get("min_distance_deg", 6.0)), int(pc.get("frame_step", 4)), pc.get("max_frames_per_clip"))
    # Keyed by what it reads: one process may build from several configs (tests, evaluation scripts).
    key = json.dumps([[str(r) for r in roots], opts])
    if _WORKER.get("bvh_key") != key:
        from autorig.data.poses import BvhPoseSource

        missing = [str(r) for r in roots if not r.exists()]
        if missing:
            # Only a note: the clips of the roots that exist still make up the mocap share;
            # with no root at all that share goes to the other pose kinds (manifest: bvh_roots_missing).
            print(f"build: bvh_roots not found, their clips are left out (see the manifest's "
                  f"pose_sources.bvh_roots_missing): {', '.join(missing)}", file=sys.stderr)
        roots = [r for r in roots if r.exists()]
        _WORKER["bvh"] = BvhPoseSource(
            roots, min_distance_deg=opts[0], frame_step=opts[1], max_frames_per_clip=opts[2],
        ) if roots else None
        _WORKER["bvh_key"] = key
    return _WORKER["bvh"]


#: Pose kinds a ``poses.mix`` may weight (see :class:`PoseProvider`).
POSE_KINDS = ("mocap", "random", "rest", "tpose_frames")


class PoseProvider:
    """Draws a character's poses from the pose sources of one split.

    Pose kinds: ``mocap`` (key frames of retargeted BVH clips,
    :class:`autorig.data.poses.BvhPoseSource`), ``random`` (the anatomical sampler,
    :class:`autorig.data.poses.RandomPoseSource`, clip ids ``random:<k>``), ``rest``
    (rest-like poses, :class:`autorig.data.poses.RestPoseSource`, clip ids
    ``rest:<kind>:<k>``) and ``tpose_frames`` (frame 0 of every clip, the calibration pose
    most mocap files start in, recorded as ``(clip id, 0)``). ``poses.mix`` gives their
    fractions, e.g. ``{mocap: 0.45, random: 0.3, rest: 0.15, tpose_frames: 0.1}``: a
    character's P poses are split among the kinds by a multinomial draw; a kind with no
    poses in this split gives its share to the others (pro rata), and the manifest names
    it. Without ``mix`` the old two-way mix by ``poses.mocap_fraction`` applies, drawn
    exactly as before (same seed, same shards).

    Every kind is split by clip id (:func:`autorig.data.poses.split_of`), so a test clip
    never reaches a training shard. With ``poses.retarget_per_character`` the chosen mocap
    and frame-0 poses are retargeted onto the character's own bind skeleton.
    """

    def __init__(self, cfg: dict, split: str):
        from autorig.data.poses import RandomPoseSource, RestPoseSource, split_of

        pc = cfg["poses"]
        self.split = split
        self.fractions = _clip_fractions(cfg)
        self.clip_seed = int(pc.get("clip_split_seed", 0))
        self.mocap_fraction = float(pc.get("mocap_fraction", 0.5))
        self.mix = _pose_mix(pc)
        self.per_character = bool(pc.get("retarget_per_character", False))
        wants_bvh = (self.mocap_fraction > 0 if self.mix is None
                     else self.mix.get("mocap", 0) > 0 or self.mix.get("tpose_frames", 0) > 0)
        self.bvh = _bvh_source(cfg) if wants_bvh else None
        self.mocap: list[tuple[str, int, int]] = []  # (clip id, frame, row in clip_rotations)
        self.first_frames: list[str] = []  # clip ids whose frame 0 is a tpose_frames pose
        if self.bvh is not None:
            for cid in self.bvh.clip_ids:
                if split_of(cid, self.fractions, self.clip_seed) != split:
                    continue
                self.mocap.extend((cid, int(f), r) for r, f in enumerate(self.bvh.frames(cid)))
            self.first_frames = [c for c in self.bvh.first_frame_clips
                                 if split_of(c, self.fractions, self.clip_seed) == split]
        self.random = RandomPoseSource(int(pc.get("random_seed", cfg["seed"])), int(pc.get("random_count", 5000)))
        self.random_ids = [k for k in range(self.random.count)
                           if split_of(f"random:{k}", self.fractions, self.clip_seed) == split]
        self.rest = None
        self.rest_ids: list[int] = []
        if self.mix is not None and self.mix.get("rest", 0) > 0:
            self.rest = RestPoseSource(int(pc.get("rest_seed", cfg["seed"])), int(pc.get("rest_count", 2000)),
                                       kinds=pc.get("rest_kinds"), exact=float(pc.get("rest_exact", 0.1)))
            self.rest_ids = [k for k in range(self.rest.count)
                             if split_of(self.rest.clip_id(k), self.fractions, self.clip_seed) == split]
        if self.mix is None:
            if not self.random_ids and not self.mocap:
                raise ValueError(f"no poses in split {split!r}")
        elif not self.kinds_available():
            raise ValueError(f"no poses in split {split!r} for the kinds of poses.mix {self.mix}")

    def pool_sizes(self) -> dict[str, int]:
        """Poses available per kind in this split."""
        return {"mocap": len(self.mocap), "random": len(self.random_ids), "rest": len(self.rest_ids),
                "tpose_frames": len(self.first_frames)}

    def kinds_available(self) -> dict[str, float]:
        """The mix's kinds that have poses in this split, with their renormalised fractions."""
        sizes = self.pool_sizes()
        w = {k: float(self.mix.get(k, 0.0)) for k in POSE_KINDS if self.mix.get(k, 0.0) > 0 and sizes[k] > 0}
        total = sum(w.values())
        return {k: v / total for k, v in w.items()} if total > 0 else {}

    def kinds_unavailable(self) -> list[str]:
        """Kinds the mix asks for that have no poses in this split (their share went to the others)."""
        if self.mix is None:
            return ["mocap"] if self.mocap_fraction > 0 and not self.mocap else []
        sizes = self.pool_sizes()
        return [k for k in POSE_KINDS if self.mix.get(k, 0.0) > 0 and sizes[k] == 0]

    def draw(self, rng: np.random.Generator, n: int, rest_joints: np.ndarray) -> list[tuple[str, int, np.ndarray]]:
        """``n`` samples ``(clip_id, frame, local_rot (22, 3, 3))``; distinct within a character
        while a kind has enough poses."""
        if self.mix is not None:
            return self._draw_mix(rng, n, rest_joints)
        n_mocap = int(rng.binomial(n, self.mocap_fraction)) if self.mocap else 0
        if not self.random_ids:
            n_mocap = n
        n_mocap = min(n_mocap, len(self.mocap))
        n_random = n - n_mocap
        out: list[tuple[str, int, np.ndarray]] = []
        if n_mocap:
            picks = rng.choice(len(self.mocap), size=n_mocap, replace=False)
            src = self.bvh.for_skeleton(rest_joints) if self.per_character else self.bvh
            for i in sorted(int(i) for i in picks):
                cid, frame, row = self.mocap[i]
                out.append((cid, frame, np.asarray(src.clip_rotations(cid)[row], dtype=np.float64)))
        if n_random:
            replace = n_random > len(self.random_ids)
            picks = rng.choice(len(self.random_ids), size=n_random, replace=replace)
            for i in picks:
                s = self.random.sample(self.random_ids[int(i)])
                out.append((s.clip_id, s.frame, np.asarray(s.local_rot, dtype=np.float64)))
        order = rng.permutation(len(out))
        return [out[i] for i in order]

    def draw_counts(self, rng: np.random.Generator, n: int) -> dict[str, int]:
        """How many of ``n`` poses each available kind gets (one multinomial draw)."""
        avail = self.kinds_available()
        counts = rng.multinomial(int(n), list(avail.values()))
        return {k: int(c) for k, c in zip(avail, counts)}

    def _draw_mix(self, rng: np.random.Generator, n: int, rest_joints: np.ndarray) -> list[tuple[str, int, np.ndarray]]:
        counts = self.draw_counts(rng, n)
        sizes = self.pool_sizes()

        def pick(kind: str) -> list[int]:
            c = counts.get(kind, 0)
            if not c:
                return []
            idx = rng.choice(sizes[kind], size=c, replace=c > sizes[kind])
            return sorted(int(i) for i in idx)

        out: list[tuple[str, int, np.ndarray]] = []
        src = None
        if counts.get("mocap") or counts.get("tpose_frames"):
            src = self.bvh.for_skeleton(rest_joints) if self.per_character else self.bvh
        for i in pick("mocap"):
            cid, frame, row = self.mocap[i]
            out.append((cid, frame, np.asarray(src.clip_rotations(cid)[row], dtype=np.float64)))
        for i in pick("random"):
            s = self.random.sample(self.random_ids[i])
            out.append((s.clip_id, s.frame, np.asarray(s.local_rot, dtype=np.float64)))
        for i in pick("rest"):
            s = self.rest.sample(self.rest_ids[i])
            out.append((s.clip_id, s.frame, np.asarray(s.local_rot, dtype=np.float64)))
        for i in pick("tpose_frames"):
            cid = self.first_frames[i]
            out.append((cid, 0, np.asarray(src.first_frame_rotations(cid), dtype=np.float64)))
        order = rng.permutation(len(out))
        return [out[i] for i in order]


def _pose_mix(pc: dict) -> dict[str, float] | None:
    """``poses.mix`` checked and normalised to sum 1, or None when the config has none."""
    mix = pc.get("mix")
    if mix is None:
        return None
    if not isinstance(mix, dict):
        raise ValueError(f"poses.mix must be a mapping of pose kind -> fraction, not {mix!r}")
    unknown = [k for k in mix if k not in POSE_KINDS]
    if unknown:
        raise ValueError(f"poses.mix: unknown pose kind {unknown[0]!r}; expected some of {', '.join(POSE_KINDS)}")
    try:
        w = {k: float(v) for k, v in mix.items()}
    except (TypeError, ValueError):
        raise ValueError(f"poses.mix: fractions must be numbers: {mix!r}") from None
    if any(v < 0 for v in w.values()) or sum(w.values()) <= 0:
        raise ValueError(f"poses.mix: fractions must be non-negative and not all zero: {mix!r}")
    total = sum(w.values())
    return {k: w.get(k, 0.0) / total for k in POSE_KINDS}


def _pose_provider(cfg: dict, split: str) -> PoseProvider:
    # Keyed by the settings it reads, so a later config in the same process never gets a stale one.
    key = json.dumps([split, cfg["seed"], cfg.get("_base_dir"), cfg["poses"]], sort_keys=True, default=str)
    cache = _WORKER.setdefault("pose_sources", {})
    if key not in cache:
        cache[key] = PoseProvider(cfg, split)
    return cache[key]


def describe_pose_sources(cfg: dict) -> dict:
    """Clip ids per split, the BVH files that were skipped and the configured roots that
    were not found (for the manifest)."""
    mix = _pose_mix(cfg["poses"])
    out: dict[str, Any] = {"mocap_fraction": float(cfg["poses"].get("mocap_fraction", 0.5)),
                           "clip_split_fractions": _clip_fractions(cfg), "splits": {}}
    if mix is not None:
        out["mix"] = mix
    bvh_used = False
    for split in SPLITS:
        prov = _pose_provider(cfg, split)
        bvh_used = bvh_used or prov.bvh is not None
        info = {"mocap_clips": sorted({c for c, _, _ in prov.mocap}),
                "mocap_frames": len(prov.mocap), "random_poses": len(prov.random_ids)}
        if mix is not None:
            info.update(rest_poses=len(prov.rest_ids), tpose_frames=len(prov.first_frames),
                        kinds_unavailable=prov.kinds_unavailable())
        out["splits"][split] = info
    wants_bvh = out["mocap_fraction"] > 0 if mix is None else (mix["mocap"] > 0 or mix["tpose_frames"] > 0)
    bvh = _bvh_source(cfg) if wants_bvh else None
    out["bvh_files"] = [str(p) for p in bvh.files] if bvh is not None else []
    out["bvh_skipped"] = list(bvh.skipped) if bvh is not None else []
    base = cfg.get("_base_dir", ".")
    out["bvh_roots_missing"] = ([str(r) for r in (_resolve(base, x) for x in (cfg["poses"].get("bvh_roots") or []))
                                 if not r.exists()] if wants_bvh else [])
    return out


def world_rotation(rng: np.random.Generator, pcfg: dict) -> np.ndarray:
    """Random facing of a sample: yaw about +Y and, with probability ``tilt_prob``, a tilt
    of up to ``tilt_deg`` (:func:`autorig.data.poses.random_root_rotation`). (3, 3)."""
    from autorig.data.poses import random_root_rotation

    if not pcfg.get("yaw", True):
        return np.eye(3)
    tilt = float(pcfg.get("tilt_deg", 0.0)) if rng.random() < float(pcfg.get("tilt_prob", 0.0)) else 0.0
    return np.asarray(random_root_rotation(rng, tilt), dtype=np.float64)


def decimate_character(char, max_vertices: int):
    """(verts, faces, weights) of the character decimated once, weights transferred."""
    from autorig.data.characters import normalise_weights
    from autorig.geometry.mesh_ops import decimate, transfer_weights

    if char.num_vertices <= max_vertices:
        from autorig.geometry.mesh_ops import remove_unreferenced

        v, f = remove_unreferenced(char.rest_verts, char.faces)
        if len(v) == char.num_vertices:
            return char.rest_verts, char.faces, char.weights
    v, f = decimate(char.rest_verts, char.faces, max_vertices)
    w = normalise_weights(transfer_weights(char.rest_verts, char.faces, char.weights, v))
    return v, f, w


def build_character(task: CharacterTask, cfg: dict) -> tuple[dict[str, np.ndarray], dict]:
    """All arrays of one shard, and a summary (timings, provenance)."""
    import torch

    from autorig.geometry.geodesic import bone_distances
    from autorig.geometry.kinematics import lbs, lbs_matrices, local_to_global, posed_joints_from_rotations
    from autorig.geometry.mesh_ops import mesh_edges
    from autorig.geometry.normalize import fit_normalization
    from autorig.geometry.voxel import compute_sdf

    timings = {"character": 0.0, "decimate": 0.0, "pose": 0.0, "sdf": 0.0, "geodesic": 0.0}
    # Seeded by (seed, character id): ids are stable (anny_<k>, rig_<file>), indices shift when sources change.
    seed = np.random.SeedSequence([int(cfg["seed"]), int.from_bytes(hashlib.sha256(task.id.encode()).digest()[:4], "big")])
    rng_char, rng_pose = (np.random.default_rng(s) for s in seed.spawn(2))
    torch.manual_seed(int(seed.generate_state(1)[0]))

    t0 = time.perf_counter()
    char = make_task_character(task, rng_char)
    timings["character"] += time.perf_counter() - t0
    if cfg.get("augment"):
        # Game-asset randomisation, once per character (all poses share its rest mesh), from
        # a generator of its own; without an ``augment:`` section nothing here draws a number.
        from autorig.data.augment import augment_character

        t0 = time.perf_counter()
        char, _ = augment_character(char, np.random.default_rng(seed.spawn(1)[0]), cfg["augment"],
                                    max_vertices=int(cfg["mesh"]["max_vertices"]), kind=task.kind,
                                    sdf_resolution=int(cfg["sdf"]["resolution"]))
        timings["augment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    v_rest, faces, weights = decimate_character(char, int(cfg["mesh"]["max_vertices"]))
    edges = mesh_edges(faces)
    timings["decimate"] += time.perf_counter() - t0

    pcfg = cfg["poses"]
    P = int(task.poses) if task.poses is not None else int(pcfg["per_character"])
    R = int(cfg["sdf"]["resolution"])
    margin = cfg["sdf"].get("margin")
    provider = _pose_provider(cfg, task.split)
    samples = provider.draw(rng_pose, P, char.rest_joints)
    b = char.rest_joints
    V = len(v_rest)
    out = {
        "verts": np.zeros((P, V, 3), np.float32),
        "joints": np.zeros((P, NUM_JOINTS, 3), np.float32),
        "rotations": np.zeros((P, NUM_JOINTS, 3, 3), np.float32),
        "sdf": np.zeros((P, R, R, R), np.float16),
        "grid_origin": np.zeros((P, 3), np.float32),
        "voxel_size": np.zeros((P,), np.float32),
        "bone_dist": np.zeros((P, V, 26), np.float16),
        "norm_scale": np.zeros((P,), np.float32),
        "norm_offset": np.zeros((P, 3), np.float32),
    }
    clips, frames = [], []
    placed = placed_mask(char)
    inside = []
    for p, (clip_id, frame, local_rot) in enumerate(samples):
        t0 = time.perf_counter()
        Rw = world_rotation(rng_pose, pcfg)
        G = np.asarray(local_to_global(np.asarray(local_rot, dtype=np.float64), list(PARENTS)))
        G = np.einsum("ab,jbc->jac", Rw, G)
        pj = np.asarray(posed_joints_from_rotations(G, b, list(PARENTS)))
        M = np.asarray(lbs_matrices(G, pj, b))
        pv = np.asarray(lbs(v_rest, weights, M))
        norm = fit_normalization(pv, up_axis="Y")
        vn = norm.apply(pv)
        jn = norm.apply(pj)
        timings["pose"] += time.perf_counter() - t0

        t0 = time.perf_counter()
        sdf = compute_sdf(vn, faces, resolution=R, **({"margin": margin} if margin is not None else {}))
        timings["sdf"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        bd = bone_distances(vn, sdf, jn)
        timings["geodesic"] += time.perf_counter() - t0
        inside.append(np.asarray(sdf.sample(jn[~placed])) < 0)

        out["verts"][p] = vn
        out["joints"][p] = jn
        out["rotations"][p] = G
        out["sdf"][p] = np.asarray(sdf.values, dtype=np.float16)
        out["grid_origin"][p] = np.asarray(sdf.spec.origin)
        out["voxel_size"][p] = float(sdf.spec.voxel_size)
        out["bone_dist"][p] = np.asarray(bd, dtype=np.float16)
        out["norm_scale"][p] = norm.scale
        out["norm_offset"][p] = norm.offset
        clips.append(str(clip_id))
        frames.append(int(frame))

    shard = {
        "faces": faces.astype(np.int32),
        "edges": np.asarray(edges).astype(np.int32),
        "weights": weights.astype(np.float32),
        "rest_verts": v_rest.astype(np.float32),
        "rest_joints": b.astype(np.float32),
        **out,
        "char_height": np.array(1.0, dtype=np.float32),
        "character": np.array(task.id),
        "clips": np.array(clips),
        "frames": np.array(frames, dtype=np.int32),
        "stylised": np.array(bool(char.stylised)),
        "source_kind": np.array(task.source_kind),
        "joint_placed": placed,
    }
    summary = {
        "id": task.id,
        "builder": BUILDER_VERSION,
        "index": task.index,
        "split": task.split,
        "kind": task.kind,
        "source_kind": task.source_kind,
        "design": task.design,
        "rel_path": task.rel_path,
        "source": char.source,
        "licence": char.licence,
        "stylised": bool(char.stylised),
        "poses": P,
        "vertices": int(V),
        "full_vertices": int(char.num_vertices),
        # share of the (unplaced) ground-truth joints strictly inside their posed mesh: a
        # shard far below the others has a mesh that lost parts (see MIN_JOINTS_INSIDE)
        "joints_inside": round(float(np.mean(np.concatenate(inside))) if inside else 1.0, 4),
        "clips": sorted(set(clips)),
        "meta": _jsonable(char.meta),
        "timings": timings,
    }
    return shard, summary


def placed_mask(char) -> np.ndarray:
    """(22,) bool: the joints a rule placed (not in the asset), which losses and metrics leave
    out: ``Character.placed`` together with the names in ``meta["placed_joints"]``."""
    placed = getattr(char, "placed", None)
    out = np.zeros(NUM_JOINTS, dtype=bool) if placed is None else np.asarray(placed, dtype=bool).reshape(NUM_JOINTS).copy()
    for name in (getattr(char, "meta", None) or {}).get("placed_joints") or []:
        out[JOINT_NAMES.index(name)] = True
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def _shard_path(out_dir: Path, task: CharacterTask) -> Path:
    return out_dir / task.split / f"{task.id}.npz"


def _summary_path(out_dir: Path, task: CharacterTask) -> Path:
    return out_dir / ".summaries" / f"{task.id}.json"


def _writer_alive(tmp: Path) -> bool:
    """Whether the process that named a temporary file ``.<name>.tmp<pid>`` still runs
    (a second build into the same folder must not delete the first one's files)."""
    pid = tmp.name.rsplit(".tmp", 1)[-1]
    if not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _run_task(args: tuple[CharacterTask, str]) -> dict:
    task, out = args
    out_dir = Path(out)
    cfg = _WORKER["cfg"]
    if _shard_path(out_dir, task).exists():  # another build into this folder finished it meanwhile
        return {"id": task.id, "index": task.index, "split": task.split, "kind": task.kind,
                "source_kind": task.source_kind, "skipped": True}
    t0 = time.perf_counter()
    try:
        shard, summary = build_character(task, cfg)
    except Exception as e:  # a bad asset is reported in the manifest, the build goes on
        return {"id": task.id, "index": task.index, "split": task.split, "kind": task.kind,
                "source_kind": task.source_kind, "error": f"{type(e).__name__}: {e}"}
    summary["timings"]["total"] = time.perf_counter() - t0
    # The summary goes first: a shard on disk always has its summary, so resuming can
    # skip on the shard alone (a kill between the two writes leaves no shard).
    sp = _summary_path(out_dir, task)
    tmp = sp.with_name(f".{sp.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(summary, sort_keys=True))
    os.replace(tmp, sp)
    write_npz(_shard_path(out_dir, task), shard)
    return summary


# --------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------


def _stale(summary: dict) -> bool:
    """A finished shard that a resumed build must redo: a rigged (``real``) character built
    before the welding fix. Anny bodies reach decimation without coincident vertices (the
    triangle-soup augmentation splits them only afterwards), so welding leaves their meshes as
    they were and their shards are kept."""
    version = summary.get("builder", 2 if "joints_inside" in summary else 1)
    kind = summary.get("source_kind") or source_kind_of(summary.get("kind", ""))
    return version < 2 and kind == "real"


def build_dataset(cfg: dict, out_dir: str | Path, workers: int | None = None, progress: bool = True,
                  limit: int | None = None, splits: list[str] | tuple[str, ...] | None = None,
                  executor=None) -> dict:
    """Build (or resume) a dataset folder; returns the manifest.

    Finished shards (their ``.npz`` exists) are skipped, except rigged characters that an older
    builder wrote (:func:`_stale`), which are rebuilt; stale temporary files from a killed run
    are removed first. ``limit`` builds only the first N planned tasks
    (benchmarks, smoke runs). ``splits`` builds only the planned characters of those splits
    (e.g. ``("val", "test")`` to re-evaluate shipped weights without the training split's
    hours); the plan, and so every shard, is the full build's, and a later run without
    ``splits`` on the same folder adds the rest.

    ``executor(cfg, args, on_result) -> workers used``, when given, runs the tasks in place of
    the local processes (:mod:`autorig.data.build_ray`): ``args`` are :func:`_run_task`'s, and
    ``on_result`` takes each result dict.
    """
    if splits is not None:
        bad = sorted(set(splits) - set(SPLITS))
        if bad or not splits:
            raise ValueError(f"unknown split(s) {', '.join(bad) or '(none given)'}; choose from {', '.join(SPLITS)}")
    out_dir = Path(out_dir)
    for split in SPLITS:
        (out_dir / split).mkdir(parents=True, exist_ok=True)
    (out_dir / ".summaries").mkdir(parents=True, exist_ok=True)
    for p in list(out_dir.glob("*/.*.tmp*")) + list(out_dir.glob(".summaries/.*.tmp*")):
        if not _writer_alive(p):
            p.unlink(missing_ok=True)
    tasks, source_info = plan_sources(cfg)
    for root in sorted({r for c in source_info for r in c.get("missing_roots", [])}):
        print(f"build: optional character root not found, built without it: {root}", file=sys.stderr)
    if limit is not None:
        tasks = tasks[: int(limit)]
    if splits is not None:
        tasks = [t for t in tasks if t.split in set(splits)]
    redo = []
    for t in tasks:
        sp = _summary_path(out_dir, t)
        if _shard_path(out_dir, t).exists() and sp.exists() and _stale(json.loads(sp.read_text())):
            redo.append(t.id)
            _shard_path(out_dir, t).unlink()   # the shard first: a shard never lacks its summary
            sp.unlink()
    if redo:
        print(f"build: rebuilding {len(redo)} rigged shards written before the builder welded flat-shaded "
              f"meshes: {', '.join(redo[:5])}{' ...' if len(redo) > 5 else ''}", file=sys.stderr)
    todo = [t for t in tasks if not _shard_path(out_dir, t).exists()]
    skipped = len(tasks) - len(todo)
    workers = int(workers if workers is not None else cfg.get("workers", 1))
    workers = max(1, min(workers, len(todo))) if todo else 1
    t_start = time.perf_counter()
    results: list[dict] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), initial=skipped, desc=f"build {cfg.get('name', '')}", unit="char",
                   file=sys.stderr)
    args = [(t, str(out_dir)) for t in todo]

    def on_result(r: dict) -> None:
        results.append(r)
        if bar:
            bar.update(1)

    if executor is not None:
        if args:
            workers = executor(cfg, args, on_result)
    elif workers == 1:
        _init_worker(cfg)
        for a in args:
            on_result(_run_task(a))
    elif args:
        import multiprocessing as mp

        # Workers do their own threading-free numerics; one thread each avoids oversubscription.
        for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(k, "1")
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(cfg,)) as pool:
            for r in pool.imap_unordered(_run_task, args, chunksize=1):
                on_result(r)
    if bar:
        bar.close()
    wall = time.perf_counter() - t_start
    manifest = write_manifest(cfg, out_dir, tasks, results, wall, workers)
    if manifest["low_joints_inside"] and progress:
        low = ", ".join(f"{k} {v:.2f}" for k, v in sorted(manifest["low_joints_inside"].items()))
        print(f"build: shards whose ground-truth joints are mostly outside their posed mesh "
              f"(share inside < {MIN_JOINTS_INSIDE}): {low}", file=sys.stderr)
    return manifest


#: shards whose ground-truth joints lie inside their posed mesh less often than this are listed in
#: the manifest (``low_joints_inside``) and reported by the build: with the welding fix the
#: game characters of ../shared have 0.49-1.0 (the thin-limbed fruit mascots lowest), before it
#: some flat-shaded ones had 0.01-0.35
MIN_JOINTS_INSIDE = 0.4


def write_manifest(cfg: dict, out_dir: Path, tasks: list[CharacterTask], new_results: list[dict],
                   wall: float, workers: int) -> dict:
    errors = {r["id"]: r["error"] for r in new_results if "error" in r}
    summaries = []
    for t in tasks:
        sp = _summary_path(out_dir, t)
        if sp.exists() and _shard_path(out_dir, t).exists():
            summaries.append(json.loads(sp.read_text()))
    counts = {s: {"characters": 0, "samples": 0, "stylised_characters": 0, "stylised_samples": 0} for s in SPLITS}
    clips = {s: set() for s in SPLITS}
    sources: dict[str, dict] = {}
    timings: dict[str, float] = {}
    placed = {}
    by_kind: dict[str, dict] = {}
    for s in summaries:
        c = counts[s["split"]]
        c["characters"] += 1
        c["samples"] += s["poses"]
        c["stylised_characters"] += int(s["stylised"])
        c["stylised_samples"] += s["poses"] * int(s["stylised"])
        clips[s["split"]].update(s["clips"])
        key = s["kind"]
        src = sources.setdefault(key, {"licences": set(), "characters": 0, "samples": 0,
                                       "splits": {x: {"characters": 0, "samples": 0} for x in SPLITS}})
        src["characters"] += 1
        src["samples"] += s["poses"]
        src["splits"][s["split"]]["characters"] += 1
        src["splits"][s["split"]]["samples"] += s["poses"]
        src["licences"].add(s["licence"])
        sk = by_kind.setdefault(s.get("source_kind") or source_kind_of(s["kind"]),
                                {x: {"characters": [], "samples": 0} for x in SPLITS})
        sk[s["split"]]["characters"].append(s["id"])
        sk[s["split"]]["samples"] += s["poses"]
        for k, v in s["timings"].items():
            timings[k] = timings.get(k, 0.0) + float(v)
        pj = (s.get("meta") or {}).get("placed_joints")
        if pj:
            placed[s["id"]] = pj
    total_samples = sum(c["samples"] for c in counts.values())
    sty_samples = sum(c["stylised_samples"] for c in counts.values())
    pose_info = {}
    try:
        if "cfg" not in _WORKER:
            _WORKER["cfg"] = cfg
        pose_info = describe_pose_sources(cfg)
    except Exception as e:  # informative only
        pose_info = {"error": str(e)}
    clean_cfg = {k: v for k, v in cfg.items() if not k.startswith("_")}
    try:
        char_sources = plan_sources(cfg)[1]
    except Exception as e:  # informative only (the plan itself succeeded before the build)
        char_sources = [{"error": str(e)}]
    base = cfg.get("_base_dir", ".")
    missing = {"character_roots": sorted({r for c in char_sources for r in c.get("missing_roots", [])}),
               "bvh_roots": [str(_resolve(base, r)) for r in (cfg["poses"].get("bvh_roots") or [])
                             if not _resolve(base, r).exists()],
               "unlisted_character_files": sorted({f for c in char_sources for f in c.get("unlisted", [])})}
    kinds = {k: {"splits": {x: {"characters": len(v[x]["characters"]), "samples": v[x]["samples"]} for x in SPLITS},
                 "samples": sum(v[x]["samples"] for x in SPLITS),
                 "share_of_samples": sum(v[x]["samples"] for x in SPLITS) / max(total_samples, 1),
                 "characters": {x: sorted(v[x]["characters"]) for x in SPLITS}}
             for k, v in sorted(by_kind.items())}
    manifest = {
        "format": "autorig-dataset",
        "builder_version": BUILDER_VERSION,
        "name": cfg.get("name"),
        "config": clean_cfg,
        "sources": {k: {"characters": v["characters"], "samples": v["samples"], "splits": v["splits"],
                        "licences": sorted(v["licences"])}
                    for k, v in sorted(sources.items())},
        # anny bodies vs real (artist-made) characters: what validation and evaluation report apart
        "source_kinds": kinds,
        "character_sources": char_sources,
        "missing": missing,
        "pose_sources": pose_info,
        "counts": counts,
        "total": {"characters": len(summaries), "samples": total_samples, "planned_characters": len(tasks)},
        "stylised_fraction": {
            "characters": (sum(c["stylised_characters"] for c in counts.values()) / max(len(summaries), 1)),
            "samples": sty_samples / max(total_samples, 1),
        },
        "splits": {s: {"characters": sorted(x["id"] for x in summaries if x["split"] == s),
                       "clips": sorted(clips[s])} for s in SPLITS},
        "placed_joints": placed,
        "low_joints_inside": {s["id"]: s["joints_inside"] for s in summaries
                              if s.get("joints_inside", 1.0) < MIN_JOINTS_INSIDE},
        "failed": errors,
        "content_hash": content_hash(out_dir),
        "timings": {
            "wall_seconds_last_run": wall,
            "workers": workers,
            "cpu_seconds_by_step": timings,
            "cpu_seconds_per_sample": {k: v / max(total_samples, 1) for k, v in timings.items()},
        },
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": os.cpu_count()},
        "joint_names": list(JOINT_NAMES),
    }
    tmp = out_dir / ".manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=False))
    os.replace(tmp, out_dir / "manifest.json")
    return manifest
