"""``autorig pose CHARACTER MOTION.bvh -o OUTDIR``: posed meshes with their ground-truth rigs.

Makes test sets: a rigged character (any FBX/GLB the loader maps onto the 22 joints,
or ``anny[:seed]`` for a generated anny body) is put into frames of a BVH clip
(retargeted with :mod:`autorig.data.retarget`), skinned with its own weights, and
each posed mesh is written next to everything that is true about it.

Frames: ``--frames 0,10,20`` (exact BVH frame indices), ``--every N`` (every N-th
frame), or ``--max-frames K`` (up to K distinct key frames by pose distance,
:func:`autorig.data.poses.select_distinct_frames`; the default, K = 10).
``--yaw DEG`` turns every pose about the vertical axis (``--yaw random`` draws one
yaw per frame from ``--seed``).

Coordinates: the character's **bind frame** (docs/DESIGN.md): right-handed, Y up,
the bind pose facing +Z with the left arm on +X, feet at y = 0 and bind height 1, so
distances in these files are in units of the character's T-pose height. The root
follows the clip's root motion (scaled by leg length), yawed with the pose.

Folder layout (the evaluation reads it; :func:`read_pose_folder` loads it)::

    OUTDIR/
      manifest.json        what was made: character (source, id, licence, missing/placed
                           joints), motion (file, clip id, fps, matched/missing joints),
                           frames, yaws, file list, frame convention, format version
      rest.obj             the bind (T-pose) mesh
      rest_rig.txt         RigNet rig of the bind pose: joints, skin weights, hierarchy
      character.glb        the rigged character (GT weights, 22 Mixamo-named joints) with
                           one animation "poses" holding the written frames, one per second;
                           in metres, as glTF's unit is (the bind frame scaled by the
                           character's height in metres, manifest "glb_metres_per_unit")
      ground_truth.npz     all ground truth, P = number of written frames:
          frames       (P,)          int32   BVH frame index of each pose
          yaw_deg      (P,)          float64 yaw applied to each pose
          joints       (P, 22, 3)    float64 posed joint positions
          rotations    (P, 22, 3, 3) float64 global joint rotations (bind -> posed, yaw included)
          local_rot    (P, 22, 3, 3) float64 local rotations (identity = bind)
          root_pos     (P, 3)        float64 posed Hips position
          posed_verts  (P, V, 3)     float32 posed mesh (the OBJ files' vertices, full precision)
          rest_verts   (V, 3)        float64 bind mesh
          faces        (F, 3)        int32
          weights      (V, 22)       float32 skin weights, rows sum to 1
          rest_joints  (22, 3)       float64 bind joints
          joint_names  (22,)         str     the 22 joint names (skeleton.JOINT_NAMES order)
          parents      (22,)         int32
      poses/pose_FFFFFF.obj        posed mesh of BVH frame F (same vertex order as rest.obj)
      poses/pose_FFFFFF_rig.txt    RigNet rig of that pose (posed joints, weights, hierarchy)

The folder appears whole or not at all: it is written to a temporary sibling and
renamed into place (``--force`` replaces an existing folder the same way).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1
DEFAULT_MAX_FRAMES = 10


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "pose",
        help="pose a rigged character with BVH frames; write posed meshes and their ground truth",
        description="Retarget frames of a BVH clip onto a rigged character (FBX/GLB, or anny[:seed]) and "
                    "write the posed meshes (OBJ, GLB) with their ground-truth joints, rotations and weights.",
    )
    p.add_argument("character", metavar="CHARACTER",
                   help="rigged character (.fbx/.glb/.gltf) or anny[:SEED] for a generated anny body")
    p.add_argument("motion", metavar="MOTION.bvh", help="BVH clip to take poses from")
    sel = p.add_mutually_exclusive_group()
    sel.add_argument("--frames", default=None, metavar="F1,F2,...", help="BVH frame indices to write")
    sel.add_argument("--every", type=int, default=None, metavar="N", help="write every N-th frame")
    sel.add_argument("--max-frames", type=int, default=None, metavar="K",
                     help=f"write up to K distinct key frames (by pose distance; default {DEFAULT_MAX_FRAMES})")
    p.add_argument("--yaw", default="0", metavar="DEG|random",
                   help="turn each pose about the vertical by DEG degrees, or 'random' per frame (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed for --yaw random (default 0)")
    p.add_argument("--joint-map", default=None, metavar="YAML",
                   help="YAML {BVH joint: target joint or null} overriding the BVH name matcher")
    p.add_argument("--no-glb", action="store_true", help="do not write character.glb")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder to create")
    p.add_argument("--force", action="store_true", help="replace OUTDIR if it exists")
    return p


# ------------------------------------------------------------------------------------------- inputs


def load_character(spec: str):
    """A :class:`autorig.data.characters.Character` from a rigged file or ``anny[:seed]``."""
    from autorig.errors import InputError

    if spec == "anny" or spec.startswith("anny:"):
        seed_s = spec.partition(":")[2] or "0"
        try:
            seed = int(seed_s)
        except ValueError:
            raise InputError(f"anny:{seed_s}: the anny seed must be an integer") from None
        try:
            from autorig.data.characters import AnnySource
        except ImportError as e:  # pragma: no cover - anny is a dependency
            raise InputError(f"anny characters need the anny package: {e}") from None
        return AnnySource().random_character(np.random.default_rng(seed), f"anny_{seed}")
    path = Path(spec)
    if not path.is_file():
        raise InputError(f"{spec}: no such file (give a rigged .fbx/.glb/.gltf or anny[:seed])")
    from autorig.data.characters import load_rigged_character

    try:
        return load_rigged_character(path, licence="see the file's source")
    except ValueError as e:
        raise InputError(f"{path.name}: cannot use as a rigged character: {e}") from None


def parse_yaws(yaw: str, n: int, seed: int) -> np.ndarray:
    from autorig.errors import InputError

    if str(yaw).strip().lower() == "random":
        return np.degrees(np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, size=n))
    try:
        return np.full(n, float(yaw))
    except ValueError:
        raise InputError(f"--yaw {yaw}: give degrees or 'random'") from None


def choose_frames(num_frames: int, local_rot_fn, frames: str | None, every: int | None,
                  max_frames: int | None) -> np.ndarray:
    """BVH frame indices to write. ``local_rot_fn(indices)`` gives retargeted (n, 22, 3, 3) rotations."""
    from autorig.errors import InputError

    if frames is not None:
        try:
            idx = [int(x) for x in frames.replace(" ", "").split(",") if x != ""]
        except ValueError:
            raise InputError(f"--frames {frames}: give comma-separated frame numbers, e.g. 0,10,20") from None
        if not idx:
            raise InputError("--frames: no frame given")
        bad = [f for f in idx if not 0 <= f < num_frames]
        if bad:
            raise InputError(f"--frames: {bad} outside the clip's frames 0..{num_frames - 1}")
        return np.asarray(sorted(set(idx)), dtype=np.int64)
    if every is not None:
        if every < 1:
            raise InputError("--every must be at least 1")
        return np.arange(0, num_frames, every, dtype=np.int64)
    k = DEFAULT_MAX_FRAMES if max_frames is None else int(max_frames)
    if k < 1:
        raise InputError("--max-frames must be at least 1")
    from autorig.data.poses import plausible_frames, select_distinct_frames

    step = max(1, num_frames // 2000)  # long clips: candidates every few frames
    cand = np.arange(0, num_frames, step)
    L = local_rot_fn(cand)
    ok = np.flatnonzero(plausible_frames(L))
    if len(ok) == 0:
        ok = np.arange(len(cand))
    keep = select_distinct_frames(L[ok], max_frames=k)
    return cand[ok[keep]]


# ------------------------------------------------------------------------------------------ writing


def write_obj(path: Path, verts: np.ndarray, faces: np.ndarray, comment: str = "") -> None:
    lines = [f"# {comment}"] if comment else []
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in np.asarray(verts, dtype=np.float64)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces, dtype=np.int64)]
    path.write_text("\n".join(lines) + "\n")


def make_pose_folder(character, motion_path: str | Path, output: str | Path, *, frames: str | None = None,
                     every: int | None = None, max_frames: int | None = None, yaw: str = "0", seed: int = 0,
                     joint_map: str | None = None, glb: bool = True, force: bool = False) -> dict[str, Any]:
    """Do what ``autorig pose`` does; returns the manifest.

    Args:
        character: a :class:`autorig.data.characters.Character` (bind frame) or a spec string
            (a rigged file path or ``anny[:seed]``).
    """
    from autorig.data.poses import split_of
    from autorig.data.retarget import build_retargeter
    from autorig.errors import InputError
    from autorig.geometry.kinematics import lbs, lbs_matrices, posed_joints_from_rotations
    from autorig.geometry.rotations import axis_angle_to_matrix
    from autorig.io.bvh import read_bvh
    from autorig.skeleton import JOINT_NAMES, PARENTS, load_name_map

    output = Path(output)
    if output.exists() and not force:
        raise InputError(f"{output}: already exists (use --force to replace it)")
    motion_path = Path(motion_path)
    if not motion_path.is_file():
        raise InputError(f"{motion_path}: no such BVH file")
    user_map = load_name_map(joint_map) if joint_map else None
    char = load_character(character) if isinstance(character, str) else character
    motion = read_bvh(motion_path)
    T = int(motion.rotations.shape[0])
    if T == 0:
        raise InputError(f"{motion_path}: the clip has no frames")
    rest = np.asarray(char.rest_joints, dtype=np.float64)
    try:
        rt = build_retargeter(motion.names, motion.parents, motion.offsets, rest, user_map=user_map)
    except ValueError as e:
        raise InputError(f"{motion_path.name}: cannot retarget: {e}") from None
    root_all = motion.root_positions()

    def retarget_frames(idx: np.ndarray):
        return rt.apply(motion.rotations[idx], root_all[idx], motion.frame_time)

    idx = choose_frames(T, lambda i: retarget_frames(i).local_rot, frames, every, max_frames)
    rm = retarget_frames(idx)
    P = len(idx)
    yaws = parse_yaws(yaw, P, seed)
    Ry = np.asarray(axis_angle_to_matrix(np.stack([np.zeros(P), np.radians(yaws), np.zeros(P)], axis=1)))
    G = np.einsum("pab,pjbc->pjac", Ry, rm.global_rot)
    local = rm.local_rot.copy()
    local[:, 0] = np.einsum("pab,pbc->pac", Ry, local[:, 0])
    root = np.einsum("pab,pb->pa", Ry, rm.root_pos)
    par = list(PARENTS)
    joints = np.asarray(posed_joints_from_rotations(G, rest, par, root))
    rest_verts = np.asarray(char.rest_verts, dtype=np.float64)
    faces = np.asarray(char.faces, dtype=np.int64)
    weights = np.asarray(char.weights, dtype=np.float64)
    posed = np.asarray(lbs(rest_verts[None], weights[None], lbs_matrices(G, joints, rest[None])))

    parent = output.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{output.name}.tmp-", dir=parent))
    try:
        from autorig.io.atomic import swap_into_place
        from autorig.io.exchange import write_rignet_rig

        (tmp / "poses").mkdir()
        write_obj(tmp / "rest.obj", rest_verts, faces, f"autorig pose: {char.id} bind (T-pose) mesh, bind frame")
        write_rignet_rig(tmp / "rest_rig.txt", rest, weights)
        files = ["rest.obj", "rest_rig.txt", "ground_truth.npz"]
        for p, f in enumerate(idx):
            stem = f"poses/pose_{int(f):06d}"
            write_obj(tmp / f"{stem}.obj", posed[p], faces,
                      f"autorig pose: {char.id} in frame {int(f)} of {motion_path.name}, yaw {yaws[p]:.3f} deg")
            write_rignet_rig(tmp / f"{stem}_rig.txt", joints[p], weights)
            files += [f"{stem}.obj", f"{stem}_rig.txt"]
        np.savez(
            tmp / "ground_truth.npz",
            frames=idx.astype(np.int32), yaw_deg=yaws.astype(np.float64), joints=joints, rotations=G,
            local_rot=local, root_pos=root, posed_verts=posed.astype(np.float32), rest_verts=rest_verts,
            faces=faces.astype(np.int32), weights=weights.astype(np.float32), rest_joints=rest,
            joint_names=np.array(JOINT_NAMES), parents=np.asarray(PARENTS, dtype=np.int32),
        )
        glb_written = False
        # a viewer shows character.glb at the character's real size; a source without one stays at 1 m tall
        glb_scale = float(char.meta.get("metres_per_unit") or 1.0)
        if glb:
            try:
                from autorig.io.gltf import write_rigged_glb
            except ImportError:
                write_rigged_glb = None
            if write_rigged_glb is not None:
                anim = {"name": "poses", "times": np.arange(P, dtype=np.float64), "local_rot": local,
                        "root_pos": root * glb_scale}
                write_rigged_glb(tmp / "character.glb", rest_verts * glb_scale, faces, weights, rest * glb_scale,
                                 animations=[anim])
                files.append("character.glb")
                glb_written = True
        jm = rt.jmap
        manifest = {
            "format": "autorig-pose-folder", "version": FORMAT_VERSION,
            "frame": "bind frame: Y up, bind pose facing +Z, left arm +X, feet at y=0, bind height 1",
            "character": {"id": char.id, "source": char.source, "licence": char.licence,
                          "stylised": bool(getattr(char, "stylised", False)),
                          "vertices": int(len(rest_verts)), "faces": int(len(faces)),
                          "missing_joints": list(char.meta.get("missing_joints", [])),
                          "placed_joints": list(char.meta.get("placed_joints", []))},
            "motion": {"file": str(motion_path), "clip_id": f"bvh:{motion_path.parent.name}/{motion_path.stem}",
                       "split": split_of(f"bvh:{motion_path.parent.name}/{motion_path.stem}"),
                       "frames_in_clip": T, "frame_time": float(motion.frame_time),
                       "matched_joints": jm.matched, "missing_joints": list(jm.missing),
                       "interpolated_joints": list(jm.interpolated), "root_scale": float(rt.scale)},
            "frames": [int(f) for f in idx], "yaw_deg": [float(y) for y in yaws],
            "selection": ({"frames": frames} if frames is not None else {"every": every} if every is not None
                          else {"max_frames": DEFAULT_MAX_FRAMES if max_frames is None else int(max_frames)}),
            "glb": glb_written, "glb_metres_per_unit": glb_scale, "files": files,
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        for d, _, fs in os.walk(tmp):
            os.chmod(d, 0o755)
            for f in fs:
                os.chmod(os.path.join(d, f), 0o644)
        swap_into_place(tmp, output)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def read_pose_folder(path: str | Path) -> dict[str, Any]:
    """Load a folder written by ``autorig pose``: the manifest plus every array of ground_truth.npz.

    Returns:
        ``{"manifest": dict, "frames": (P,), "joints": (P, 22, 3), ...}`` (keys as in the
        module docstring) and ``"obj_paths"``: the posed OBJ files in frame order.
    """
    from autorig.errors import InputError

    path = Path(path)
    man = path / "manifest.json"
    if not man.is_file():
        raise InputError(f"{path}: not an autorig pose folder (no manifest.json)")
    manifest = json.loads(man.read_text())
    if manifest.get("format") != "autorig-pose-folder":
        raise InputError(f"{path}: manifest.json is not an autorig pose folder's")
    with np.load(path / "ground_truth.npz", allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files}
    out["manifest"] = manifest
    out["obj_paths"] = [path / "poses" / f"pose_{int(f):06d}.obj" for f in out["frames"]]
    return out


def run(args) -> int:
    man = make_pose_folder(args.character, args.motion, args.output, frames=args.frames, every=args.every,
                           max_frames=args.max_frames, yaw=args.yaw, seed=args.seed, joint_map=args.joint_map,
                           glb=not args.no_glb, force=args.force)
    print(f"autorig pose: wrote {len(man['frames'])} poses of {man['character']['id']} "
          f"(frames {man['frames'][0]}..{man['frames'][-1]} of {Path(args.motion).name}) to {args.output}")
    return 0
