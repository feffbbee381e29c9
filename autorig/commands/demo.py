"""``autorig demo``: rig an embedded default character end to end.

The default character is generated, never downloaded: an anny body in a sampled
pose when the ``data`` extra (anny) is installed, otherwise a procedural humanoid
built here as a smooth union of tapered capsules around a posed 22-joint skeleton
and meshed with marching cubes. The procedural one needs only numpy and
scikit-image, so ``autorig demo`` works on a fresh ``pip install autorig``; it also
serves the tests and the benchmark as a posed character with exact ground truth.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autorig.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

# ----------------------------------------------------------------------------------
# Procedural humanoid
# ----------------------------------------------------------------------------------

#: Bind (T-pose) joints of the procedural humanoid in metres: Y up, facing +Z,
#: left arm along +X, feet on y = 0 (about 1.75 m tall).
_BIND_LEFT = {
    "LeftShoulder": (0.06, 1.43, -0.01),
    "LeftArm": (0.18, 1.42, -0.02),
    "LeftForeArm": (0.46, 1.42, -0.03),
    "LeftHand": (0.71, 1.42, -0.02),
    "LeftUpLeg": (0.09, 0.93, 0.0),
    "LeftLeg": (0.095, 0.51, 0.01),
    "LeftFoot": (0.10, 0.09, -0.02),
    "LeftToeBase": (0.11, 0.025, 0.12),
}
_BIND_CENTRE = {
    "Hips": (0.0, 0.96, 0.0),
    "Spine": (0.0, 1.06, 0.0),
    "Spine1": (0.0, 1.18, 0.0),
    "Spine2": (0.0, 1.31, -0.01),
    "Neck": (0.0, 1.49, -0.02),
    "Head": (0.0, 1.58, 0.0),
}


def procedural_bind_joints() -> np.ndarray:
    """(22, 3) bind joints of the procedural humanoid, metres."""
    out = np.zeros((NUM_JOINTS, 3))
    for n, p in _BIND_CENTRE.items():
        out[JOINT_INDEX[n]] = p
    for n, (x, y, z) in _BIND_LEFT.items():
        out[JOINT_INDEX[n]] = (x, y, z)
        out[JOINT_INDEX["Right" + n[4:]]] = (-x, y, z)
    return out


# Primitives: (joint it is rigid to, start, end, radius at start, radius at end,
# anisotropic scale in that joint's bind frame). Endpoints are joint names or
# (joint name, offset) so the shape follows the skeleton proportions.
def _primitives() -> list[tuple]:
    prims = [
        ("Hips", ("LeftUpLeg", (0.0, 0.03, 0.0)), ("RightUpLeg", (0.0, 0.03, 0.0)), 0.105, 0.105, (1.0, 1.0, 0.9)),
        ("Hips", ("Hips", (0.0, -0.02, 0.0)), "Spine", 0.115, 0.115, (1.25, 1.0, 0.85)),
        ("Spine", "Spine", "Spine1", 0.112, 0.118, (1.25, 1.0, 0.82)),
        ("Spine1", "Spine1", "Spine2", 0.12, 0.13, (1.3, 1.0, 0.82)),
        ("Spine2", "Spine2", ("Neck", (0.0, -0.05, 0.0)), 0.13, 0.10, (1.35, 1.0, 0.8)),
        ("Neck", "Neck", ("Head", (0.0, 0.02, 0.0)), 0.05, 0.048, (1.0, 1.0, 1.0)),
        ("Head", ("Head", (0.0, 0.06, 0.015)), ("Head", (0.0, 0.12, 0.0)), 0.092, 0.085, (0.88, 1.0, 1.0)),
        ("Head", ("Head", (0.0, 0.07, 0.06)), ("Head", (0.0, 0.05, 0.09)), 0.02, 0.015, (1.0, 1.0, 1.0)),
    ]
    for side in ("Left", "Right"):
        sgn = 1.0 if side == "Left" else -1.0
        s = side
        prims += [
            (s + "Shoulder", s + "Shoulder", s + "Arm", 0.055, 0.058, (1.0, 1.0, 1.0)),
            (s + "Arm", s + "Arm", s + "ForeArm", 0.05, 0.04, (1.0, 1.0, 1.0)),
            (s + "ForeArm", s + "ForeArm", s + "Hand", 0.039, 0.03, (1.0, 1.0, 1.0)),
            (s + "Hand", s + "Hand", (s + "Hand", (sgn * 0.15, 0.0, 0.0)), 0.034, 0.024, (1.0, 0.55, 1.15)),
            (s + "Hand", (s + "Hand", (sgn * 0.02, 0.0, 0.04)), (s + "Hand", (sgn * 0.07, -0.01, 0.06)),
             0.014, 0.012, (1.0, 1.0, 1.0)),
            (s + "UpLeg", s + "UpLeg", s + "Leg", 0.085, 0.058, (1.0, 1.0, 1.0)),
            (s + "Leg", s + "Leg", s + "Foot", 0.056, 0.04, (1.0, 1.0, 1.0)),
            (s + "Foot", (s + "Foot", (0.0, -0.035, -0.045)), s + "ToeBase", 0.045, 0.036, (1.0, 0.75, 1.0)),
            (s + "ToeBase", s + "ToeBase", (s + "ToeBase", (0.0, -0.005, 0.075)), 0.032, 0.026, (1.15, 0.7, 1.0)),
        ]
    return prims


def _point(spec, bind: np.ndarray) -> np.ndarray:
    if isinstance(spec, str):
        return bind[JOINT_INDEX[spec]].copy()
    name, off = spec
    return bind[JOINT_INDEX[name]] + np.asarray(off)


#: Hand-made poses: local rotations, intrinsic XYZ Euler degrees per joint.
POSES: dict[str, dict[str, tuple[float, float, float]]] = {
    "tpose": {},
    "walk": {
        "Hips": (0, 25, 0), "Spine1": (4, -8, 0), "Neck": (-6, 10, 0), "Head": (8, 12, 0),
        "LeftArm": (0, 0, -65), "LeftForeArm": (0, -35, 0), "RightArm": (0, 10, 62), "RightForeArm": (0, 50, 0),
        "LeftUpLeg": (-28, 0, 0), "LeftLeg": (20, 0, 0), "LeftFoot": (5, 0, 0),
        "RightUpLeg": (18, 0, 4), "RightLeg": (35, 0, 0), "RightFoot": (-10, 0, 0),
        "LeftHand": (0, 0, -10), "RightHand": (0, 0, 15),
    },
    "wave": {
        "Hips": (0, -35, 0), "Spine": (0, 0, 4), "Spine2": (0, 10, 0), "Head": (-10, -20, 0),
        "RightArm": (0, 0, -40), "RightForeArm": (0, 0, -70), "RightHand": (0, 20, 0),
        "LeftArm": (0, 0, -72), "LeftForeArm": (0, -20, 0),
        "LeftUpLeg": (0, 0, 8), "RightUpLeg": (-10, 0, -4), "RightLeg": (15, 0, 0),
    },
    "crouch": {
        "Hips": (15, 60, 0), "Spine": (12, 0, 0), "Spine1": (10, 0, 0), "Head": (-25, 0, 0),
        "LeftArm": (-30, 0, -50), "LeftForeArm": (0, -80, 0), "RightArm": (-30, 0, 50), "RightForeArm": (0, 80, 0),
        "LeftUpLeg": (-95, 0, -6), "LeftLeg": (100, 0, 0), "LeftFoot": (-15, 0, 0),
        "RightUpLeg": (-70, 0, 10), "RightLeg": (110, 0, 0), "RightFoot": (-30, 0, 0),
    },
}

#: Joint limits for random poses: (min, max) XYZ degrees. Unlisted joints stay at rest.
_RANDOM_LIMITS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "Hips": ((-10, -180, -8), (25, 180, 8)),
    "Spine": ((-10, -15, -10), (25, 15, 10)),
    "Spine1": ((-8, -15, -8), (20, 15, 8)),
    "Spine2": ((-8, -15, -8), (15, 15, 8)),
    "Neck": ((-20, -30, -10), (20, 30, 10)),
    "Head": ((-25, -40, -15), (25, 40, 15)),
    "LeftArm": ((-60, -40, -85), (60, 60, 40)),
    "RightArm": ((-60, -60, -40), (60, 40, 85)),
    "LeftForeArm": ((0, -120, -10), (0, 0, 10)),
    "RightForeArm": ((0, 0, -10), (0, 120, 10)),
    "LeftUpLeg": ((-80, -20, -5), (25, 20, 35)),
    "RightUpLeg": ((-80, -20, -35), (25, 20, 5)),
    "LeftLeg": ((0, 0, 0), (110, 0, 0)),
    "RightLeg": ((0, 0, 0), (110, 0, 0)),
    "LeftFoot": ((-30, 0, 0), (30, 0, 0)),
    "RightFoot": ((-30, 0, 0), (30, 0, 0)),
}


def random_pose(rng: np.random.Generator) -> dict[str, tuple[float, float, float]]:
    """A random plausible pose within :data:`_RANDOM_LIMITS`."""
    return {n: tuple(rng.uniform(lo, hi)) for n, (lo, hi) in _RANDOM_LIMITS.items()}


def pose_rotations(pose: dict[str, tuple[float, float, float]]) -> np.ndarray:
    """(22, 3, 3) local rotations from a pose dict (intrinsic XYZ degrees)."""
    from autorig.geometry.rotations import euler_to_matrix

    angles = np.zeros((NUM_JOINTS, 3))
    for n, a in pose.items():
        angles[JOINT_INDEX[n]] = np.radians(a)
    return euler_to_matrix(angles, order="XYZ")


@dataclass
class ProceduralCharacter:
    """A posed procedural humanoid with its exact rig.

    Attributes:
        verts: (V, 3) posed mesh, metres, Y up, feet on y = 0.
        faces: (F, 3) int64 triangles, outward oriented, one closed shell.
        joints: (22, 3) posed joints.
        global_rot: (22, 3, 3) bind -> posed global rotations.
        bind_joints: (22, 3) T-pose joints (same root as ``joints``).
        weights: (V, 22) smooth proxy skin weights (from primitive distances).
        pose: the pose dict.
    """

    verts: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    global_rot: np.ndarray
    bind_joints: np.ndarray
    weights: np.ndarray
    pose: dict


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (blends shapes within ``k`` of each other)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _blended_field(points: np.ndarray, prims_posed: list[tuple], blend: float) -> np.ndarray:
    """(N,) smooth union (of the 4 nearest primitives) at points (N, 3)."""
    out = np.empty(len(points), dtype=np.float32)
    for start in range(0, len(points), 1 << 18):
        d = _primitive_distances(points[start:start + (1 << 18)], prims_posed)
        d.sort(axis=0)
        acc = d[0]
        for r in range(1, min(4, len(d))):
            acc = _smin(acc, d[r], blend)
        out[start:start + len(acc)] = acc
    return out


def _primitive_distances(points: np.ndarray, prims_posed: list[tuple]) -> np.ndarray:
    """(P, N) approximate signed distance of points (N, 3) to each posed primitive."""
    out = np.empty((len(prims_posed), len(points)), dtype=np.float32)
    for i, (p_j, R_j, b_j, a, b, ra, rb, scale) in enumerate(prims_posed):
        # Evaluate in the joint's bind frame, where the primitive is defined.
        q = (points - p_j) @ R_j + b_j
        ab = b - a
        t = np.clip(((q - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = (q - (a + t[:, None] * ab)) / scale
        out[i] = np.linalg.norm(d, axis=1) * min(scale) - (ra + (rb - ra) * t)
    return out


def procedural_humanoid(
    pose: str | dict = "walk",
    target_vertices: int | None = 8000,
    voxel_size: float | None = None,
    yaw_degrees: float = 0.0,
    height: float = 1.75,
    seed: int = 0,
) -> ProceduralCharacter:
    """Generate a posed humanoid mesh with its exact skeleton.

    Args:
        pose: a name in :data:`POSES`, ``"random"`` (seeded by ``seed``) or a pose dict.
        target_vertices: approximate vertex count; the marching-cubes step is chosen
            for it (ignored when ``voxel_size`` is given).
        voxel_size: marching-cubes step in metres (before the ``height`` scaling).
        yaw_degrees: extra rotation of the whole character about +Y.
        height: scale factor applied so the bind pose is about this tall (metres).
    """
    from skimage.measure import marching_cubes

    from autorig.geometry.kinematics import forward_kinematics
    from autorig.geometry.rotations import axis_rotation

    if isinstance(pose, str):
        pose_d = random_pose(np.random.default_rng(seed)) if pose == "random" else dict(POSES[pose])
    else:
        pose_d = dict(pose)
    bind = procedural_bind_joints()
    local = pose_rotations(pose_d)
    yaw = axis_rotation("Y", np.asarray(np.radians(yaw_degrees)))
    local[0] = yaw @ local[0]
    offsets = np.array([bind[j] - (bind[PARENTS[j]] if PARENTS[j] >= 0 else 0.0) for j in range(NUM_JOINTS)])
    glob, posed = forward_kinematics(local, offsets, list(PARENTS), bind[0])

    prims = _primitives()
    owners = np.array([JOINT_INDEX[p[0]] for p in prims])
    prims_posed = [
        (posed[j], glob[j], bind[j], _point(a, bind), _point(b, bind), ra, rb, np.asarray(s))
        for (j, (_, a, b, ra, rb, s)) in zip(owners, prims)
    ]
    ends = np.concatenate([[posed[j] + glob[j] @ (q[3] - bind[j]), posed[j] + glob[j] @ (q[4] - bind[j])]
                           for j, q in zip(owners, prims_posed)])
    pad = 0.15
    lo, hi = ends.min(0) - pad, ends.max(0) + pad
    if voxel_size is None:
        # Marching cubes gives about 1.5 vertices per voxel-area of surface; the body's
        # area is about 1.9 m^2 at this size.
        n = max(int(target_vertices or 8000), 500)
        voxel_size = float(np.sqrt(1.5 * 1.9 / n))
    h = float(voxel_size)
    axes = [np.arange(lo[i], hi[i] + h, h) for i in range(3)]
    shape = tuple(len(a) for a in axes)
    blend = 0.025
    # Narrow band: the blended field is evaluated exactly only near the surface, found
    # from a grid 4x coarser; elsewhere the coarse field, upsampled, has the right sign.
    step = 4
    coarse_axes = [a[::step] for a in axes]
    coarse = _blended_field(np.stack(np.meshgrid(*coarse_axes, indexing="ij"), -1).reshape(-1, 3), prims_posed,
                            blend).reshape(tuple(len(a) for a in coarse_axes))
    from scipy.ndimage import map_coordinates

    fine_idx = np.stack(np.meshgrid(*[np.arange(n) / step for n in shape], indexing="ij"), 0)
    field = map_coordinates(coarse, fine_idx.reshape(3, -1), order=1, mode="nearest").astype(np.float32)
    near = np.flatnonzero(np.abs(field) < 1.2 * step * h)
    if len(near):
        ijk = np.stack(np.unravel_index(near, shape), -1)
        pts = np.stack([axes[k][ijk[:, k]] for k in range(3)], -1)
        field[near] = _blended_field(pts, prims_posed, blend)
    vol = field.reshape(shape)
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=(h, h, h))
    verts = verts + lo
    faces = faces.astype(np.int64)
    # skimage orients triangles by the field gradient; make normals point outwards.
    tri = verts[faces]
    vol_sign = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    if vol_sign < 0:
        faces = faces[:, ::-1].copy()
    # Keep the largest connected piece (tiny blobs can appear at blend seams).
    verts, faces = _largest_component(verts, faces)
    d = _primitive_distances(verts, prims_posed)
    # Proxy weights: soft assignment to the owning joints of the nearest primitives.
    soft = np.exp(-(d - d.min(0, keepdims=True)) / 0.015)
    w = np.zeros((len(verts), NUM_JOINTS))
    np.add.at(w.T, owners, soft)
    w /= w.sum(1, keepdims=True)
    # Feet on the ground, and the requested size.
    ground = verts[:, 1].min()
    shift = np.array([0.0, -ground, 0.0])
    s = height / 1.75
    verts = (verts + shift) * s
    posed = (posed + shift) * s
    bind_out = (bind - bind[0]) * s + posed[0]  # same root as the posed skeleton
    return ProceduralCharacter(verts, faces, posed, glob, bind_out, w.astype(np.float32), pose_d)


def _largest_component(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    V = len(verts)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(V, V))
    n, lab = connected_components(g, directed=False)
    if n > 1:
        keep_lab = np.bincount(lab).argmax()
        keep = lab == keep_lab
        remap = np.cumsum(keep) - 1
        fkeep = keep[faces[:, 0]]
        verts, faces = verts[keep], remap[faces[fkeep]]
    return verts, faces


# ----------------------------------------------------------------------------------
# The default character
# ----------------------------------------------------------------------------------


@dataclass
class DemoCharacter:
    """The posed mesh ``autorig demo`` rigs, and where it came from."""

    verts: np.ndarray
    faces: np.ndarray
    joints: np.ndarray | None
    description: str


def anny_character(seed: int = 0, pose: str | dict = "walk") -> DemoCharacter:
    """An anny body (``data`` extra) re-bound by :mod:`autorig.data.characters`, posed by LBS.

    Raises ImportError when anny or the data module is unavailable.
    """
    from autorig.data.characters import AnnySource
    from autorig.geometry.kinematics import forward_kinematics, lbs, lbs_matrices

    char = AnnySource().random_character(np.random.default_rng(seed), f"anny-{seed}")
    local = pose_rotations(POSES[pose] if isinstance(pose, str) else pose)
    b = np.asarray(char.rest_joints, dtype=np.float64)
    offsets = np.array([b[j] - (b[PARENTS[j]] if PARENTS[j] >= 0 else 0.0) for j in range(NUM_JOINTS)])
    glob, posed = forward_kinematics(local, offsets, list(PARENTS), b[0])
    verts = lbs(np.asarray(char.rest_verts), np.asarray(char.weights), lbs_matrices(glob, posed, b))
    scale = 1.75 / float(np.ptp(char.rest_verts[:, 1]))  # bind frame has height 1: make it metres
    return DemoCharacter(verts * scale, np.asarray(char.faces), posed * scale, f"anny body {char.id}, pose {pose!r}")


def default_character(kind: str = "auto", pose: str = "walk", seed: int = 0,
                      target_vertices: int = 6000) -> DemoCharacter:
    """The demo's posed character: ``kind`` is ``anny``, ``procedural`` or ``auto``
    (anny when installed, else procedural)."""
    if kind in ("auto", "anny"):
        try:
            return anny_character(seed, pose)
        except ImportError:
            if kind == "anny":
                from autorig.errors import InputError

                raise InputError("--character anny needs the data extra: pip install 'autorig[data]'") from None
    c = procedural_humanoid(pose, target_vertices=target_vertices, seed=seed)
    return DemoCharacter(c.verts, c.faces, c.joints,
                         f"procedural capsule humanoid, pose {pose!r}, {len(c.verts)} vertices")


# ----------------------------------------------------------------------------------
# Command
# ----------------------------------------------------------------------------------


def add_parser(subparsers) -> argparse.ArgumentParser:
    from autorig.commands.rig import add_common_options
    from autorig.commands.rig_folder import DEFAULT_FORMATS

    p = subparsers.add_parser(
        "demo", help="rig a built-in posed character end to end and write ./autorig-demo/",
        description="Generate a posed character (an anny body with the data extra, else a procedural humanoid), "
                    "rig it, and write every output plus the input mesh to a folder.")
    p.add_argument("-o", "--output", default="autorig-demo", metavar="OUTDIR",
                   help="output folder (default: ./autorig-demo)")
    add_common_options(p)
    p.add_argument("--character", choices=["auto", "anny", "procedural"], default="procedural",
                   help="which built-in character (default: procedural, which needs no extra packages; "
                        "auto uses anny when installed)")
    p.add_argument("--pose", choices=sorted(POSES), default="walk", help="the character's pose (default: walk)")
    p.add_argument("--seed", type=int, default=0, help="anny body seed")
    p.add_argument("--no-preview", action="store_true", help="skip preview.png")
    p.add_argument("--format", default=",".join(DEFAULT_FORMATS), help=argparse.SUPPRESS)
    return p


def run(args) -> int:
    from autorig.commands.rig import parse_formats, thread_count
    from autorig.commands.rig_folder import rig_to_folder, write_obj_arrays
    from autorig.errors import AutorigError, MeshInputError, UsageError, one_line

    try:
        formats = parse_formats(args.format)
        if args.no_preview and "png" in formats:
            formats.remove("png")
        threads = thread_count(args)
        t0 = time.perf_counter()
        char = default_character(args.character, args.pose, args.seed)
        t_gen = time.perf_counter() - t0
        print(f"character: {char.description} (generated in {t_gen:.2f}s)")
        result, written, _ = rig_to_folder(
            (char.verts, char.faces), args.output, formats=formats, up_axis=args.up_axis or "Y",
            device=args.device, max_vertices=args.max_vertices, weights=args.weights, resolution=args.resolution,
            threads=threads,
            title="autorig demo: " + char.description,
            extra_files={"input.obj": lambda p: write_obj_arrays(p, char.verts, char.faces, "autorig demo input")})
    except UsageError as e:
        print(f"autorig demo: error: {e}", file=sys.stderr)
        return 2
    except MeshInputError as e:
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return e.exit_code
    except (AutorigError, OSError, ValueError) as e:
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return 1
    out = Path(args.output)
    for w in result.warnings:
        print(f"warning: {w}")
    print(f"wrote {out}/:")
    for name in written:
        print(f"  {name:<14} {(out / name).stat().st_size / 1024:8.1f} KiB")
    print("stage timings:")
    for k, v in result.timings.items():
        if k != "total":
            print(f"  {k:<10} {v:7.3f} s")
    print(f"  {'total':<10} {result.timings.get('total', 0.0):7.3f} s (exports excluded)")
    from autorig.commands.rig import verdict_line

    print(verdict_line(result))
    return 0
