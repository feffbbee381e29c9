"""Joints given by hand: the file ``autorig rig --joints`` reads and the viewer's editor writes.

Three forms are read, all JSON:

- ``{"LeftUpLeg": [x, y, z], ...}``: any subset of the 22 joints (a ``mixamorig:`` prefix is
  allowed), in the input file's own coordinates and units;
- the same object with Mixamo's auto-rigger markers among (or instead of) the joint names:
  ``chin``, ``left_wrist``, ``right_wrist``, ``left_elbow``, ``right_elbow``, ``left_knee``,
  ``right_knee``, ``groin``; each is the position of the joint it marks (:data:`MARKERS`);
- an earlier output's ``report.json``: its posed joints (written in the Y-up output frame;
  its ``up_axis_rotation`` takes them back to the input's coordinates).

A file is refused, with one line naming the problem, for anything but the above: an unknown
name, a coordinate that is not a finite number, a joint given twice (a repeated key, or a
joint and its marker), no joints at all; and, once the mesh is read, a joint far outside the
mesh's bounding box (:func:`check_inside`), the usual sign of the wrong units or axes.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, strip_prefix

#: Mixamo's markers -> the joint each places. Mixamo's neck-head joint sits at the chin's
#: height and its hips joint at the groin's; a marker is taken as that joint's position.
MARKERS: dict[str, str] = {
    "chin": "Head", "groin": "Hips",
    "left_wrist": "LeftHand", "right_wrist": "RightHand",
    "left_elbow": "LeftForeArm", "right_elbow": "RightForeArm",
    "left_knee": "LeftLeg", "right_knee": "RightLeg",
}
#: A joint may lie this far (times the box's largest extent) outside the mesh's bounding box.
OUTSIDE_MARGIN = 0.25
#: Files larger than this are not joint files (the largest report.json is a few KiB).
MAX_BYTES = 4 << 20


class JointsFileError(InputError):
    """A ``--joints`` file that cannot be used; ``autorig rig`` exits with ``exit_code``."""

    exit_code = 9


@dataclass
class GivenJoints:
    """Joints fixed by hand, in the input file's coordinates.

    Attributes:
        positions: joint name -> (3,) position, file coordinates and units.
        source: where they came from (a path, or "viewer").
        markers: joint name -> the Mixamo marker that gave it (only those given as markers).
        automatic: (22, 3) file coordinates of the automatic rig they correct, when known
            (a report.json of an automatic rig, or one that recorded its automatic joints).
    """

    positions: dict[str, np.ndarray]
    source: str = ""
    markers: dict[str, str] = field(default_factory=dict)
    automatic: np.ndarray | None = None

    @property
    def names(self) -> list[str]:
        """The given joints in skeleton order."""
        return [n for n in JOINT_NAMES if n in self.positions]

    def array(self) -> np.ndarray:
        """(22, 3) file coordinates, NaN rows for the joints not given."""
        out = np.full((NUM_JOINTS, 3), np.nan)
        for n, p in self.positions.items():
            out[JOINT_INDEX[n]] = p
        return out


def read_joints_file(path: str | Path) -> GivenJoints:
    """Read and validate a joints file (see the module docstring); raises JointsFileError."""
    p = Path(path)
    name = str(path)
    try:
        if not p.is_file():
            raise JointsFileError(f"--joints {name}: no such file")
        if p.stat().st_size > MAX_BYTES:
            raise JointsFileError(f"--joints {name}: {p.stat().st_size} bytes; a joints file is a small JSON object")
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise JointsFileError(f"--joints {name}: cannot read it ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise JointsFileError(f"--joints {name}: not a UTF-8 JSON file") from None
    return parse_joints(text, source=name)


def parse_joints(text: str, source: str = "joints") -> GivenJoints:
    """:func:`read_joints_file` on a JSON string."""
    pairs_seen: list[list[tuple[str, object]]] = []

    def keep_pairs(pairs):
        pairs_seen.append(pairs)
        return dict(pairs)

    try:
        obj = json.loads(text, object_pairs_hook=keep_pairs)
    except ValueError as e:
        raise JointsFileError(f"{source}: not valid JSON ({e})") from None
    if not isinstance(obj, dict):
        raise JointsFileError(f"{source}: expected a JSON object of joint names to [x, y, z]")
    top = pairs_seen[-1]  # the outermost object is the last one the parser closes
    if _is_report(obj):
        return _from_report(obj, source)
    return _from_pairs(top, source)


def _is_report(obj: dict) -> bool:
    j = obj.get("joints")
    return isinstance(j, dict) and "up_axis_rotation" in obj and all(isinstance(v, dict) for v in j.values())


def _point(value, what: str, source: str) -> np.ndarray:
    ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
    if not ok:
        raise JointsFileError(f"{source}: {what}: expected [x, y, z] (three numbers), got {json.dumps(value)[:60]}")
    if not all(math.isfinite(float(x)) for x in value):
        raise JointsFileError(f"{source}: {what}: NaN or infinite coordinate {list(value)}")
    return np.asarray(value, dtype=np.float64)


def _joint_name(key: str) -> str | None:
    """The skeleton joint a key names (a joint, with or without a Mixamo prefix), or None."""
    n = strip_prefix(str(key))
    return n if n in JOINT_INDEX else None


def _from_pairs(pairs: list[tuple[str, object]], source: str) -> GivenJoints:
    if not pairs:
        raise JointsFileError(f"{source}: no joints in the file")
    unknown = [k for k, _ in pairs if _joint_name(k) is None and k.lower() not in MARKERS]
    if unknown:
        raise JointsFileError(f"{source}: unknown joint or marker name{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(map(repr, unknown[:6]))}; expected the 22 joints "
                              f"({', '.join(JOINT_NAMES[:3])}, ...) or the markers {', '.join(MARKERS)}")
    positions: dict[str, np.ndarray] = {}
    by: dict[str, str] = {}
    markers: dict[str, str] = {}
    for key, value in pairs:
        joint = _joint_name(key) or MARKERS[key.lower()]
        if joint in positions:
            first = by[joint]
            what = f"{key!r} repeats {first!r}" if first != key else f"{key!r} appears twice"
            raise JointsFileError(f"{source}: joint {joint} given twice ({what})")
        positions[joint] = _point(value, key, source)
        by[joint] = key
        if _joint_name(key) is None:
            markers[joint] = key.lower()
    return GivenJoints(positions, source, markers)


def _from_report(obj: dict, source: str) -> GivenJoints:
    try:
        R = np.asarray(obj["up_axis_rotation"], dtype=np.float64).reshape(3, 3)
    except (TypeError, ValueError):
        raise JointsFileError(f"{source}: report.json has no valid up_axis_rotation") from None
    if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise JointsFileError(f"{source}: report.json's up_axis_rotation is not a rotation")
    joints = obj["joints"]
    unknown = [k for k in joints if _joint_name(k) is None]
    if unknown:
        raise JointsFileError(f"{source}: unknown joint name{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(map(repr, unknown[:6]))} in report.json")
    positions = {}
    for k, v in joints.items():
        if "posed" not in v:
            raise JointsFileError(f"{source}: report.json joint {k} has no posed position")
        # output frame x_out = R x_file, so x_file = R^T x_out
        positions[_joint_name(k)] = R.T @ _point(v["posed"], f"{k}.posed", source)
    if not positions:
        raise JointsFileError(f"{source}: no joints in report.json")
    auto = obj.get("automatic_joints")
    automatic = None
    if isinstance(auto, dict) and set(auto) == set(JOINT_NAMES):
        automatic = np.stack([R.T @ _point(auto[n], f"automatic_joints.{n}", source) for n in JOINT_NAMES])
    elif not obj.get("given_joints") and len(positions) == NUM_JOINTS:
        # an automatic rig's report: its joints are the automatic ones
        automatic = np.stack([positions[n] for n in JOINT_NAMES])
    return GivenJoints(positions, source, {}, automatic)


def check_inside(given: GivenJoints, file_verts: np.ndarray) -> None:
    """Refuse joints far outside the mesh's bounding box (file coordinates).

    Args:
        file_verts: (V, 3) the input mesh as in the file.
    """
    v = np.asarray(file_verts, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    slack = OUTSIDE_MARGIN * float(np.max(hi - lo))
    far = []
    for n in given.names:
        p = given.positions[n]
        d = float(np.linalg.norm(np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)))
        if d > slack:
            far.append((n, d))
    if far:
        n, d = max(far, key=lambda t: t[1])
        label = given.markers.get(n, n)
        raise JointsFileError(
            f"{given.source}: {len(far)} joint{'s lie' if len(far) > 1 else ' lies'} far outside the mesh's "
            f"bounding box ({label} by {d:.3g}, the box is {np.round(lo, 3).tolist()} .. {np.round(hi, 3).tolist()}); "
            "joints are given in the input's own coordinates and units")


def write_joints_file(path: str | Path, positions: np.ndarray) -> None:
    """Write (22, 3) file-coordinate joints as a ``--joints`` file, atomically."""
    from autorig.io.atomic import atomic_write_text

    p = np.asarray(positions, dtype=np.float64).reshape(NUM_JOINTS, 3)
    atomic_write_text(path, json.dumps({n: [round(float(x), 6) for x in p[i]] for i, n in enumerate(JOINT_NAMES)},
                                       indent=1) + "\n")
