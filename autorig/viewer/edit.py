"""The viewer's editor, server side: re-rig an output folder with the joints a person moved.

``autorig view OUT --edit`` lets the page post the edited joints (the Y-up output frame, as
``report.json`` and ``rigged.glb`` hold them). :class:`Editor` validates them, takes them back
to the input's coordinates, reruns the rig from the input file with every joint given (so
JointNet does not run) and writes the new rig into the same folder
(:func:`autorig.io.atomic.update_dir_in_place`: nothing outside the folder is written, and a
failed run leaves the old rig in place). The networks are loaded once per server.
"""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.io.joints_file import GivenJoints, JointsFileError, parse_joints
from autorig.skeleton import JOINT_NAMES

#: The demo writes its generated input here (it has no input file of its own).
DEMO_INPUT = "input.obj"


class Busy(InputError):
    """A re-rig is already running."""


class Editor:
    """Re-rigs one output folder; ``rig`` and ``save_joints`` are what the server's POSTs call."""

    def __init__(self, folder: str | Path, threads: int | None = None):
        self.folder = Path(folder).resolve()
        self.threads = threads
        self._pipe = None
        self._pipe_key = None
        self._lock = threading.Lock()  # one pipeline user at a time (warm-up, re-rigs)
        self._gate = threading.Lock()  # a second re-rig request while one runs is refused

    # ------------------------------------------------------------------ the folder

    def report(self) -> dict:
        try:
            r = json.loads((self.folder / "report.json").read_text())
        except (OSError, ValueError):
            raise InputError(f"{self.folder}: no readable report.json; re-rigging needs autorig rig's output") from None
        if not isinstance(r, dict) or "up_axis_rotation" not in r:
            raise InputError(f"{self.folder}/report.json is not autorig rig's report")
        return r

    def input_file(self, report: dict) -> Path:
        """The mesh the folder was rigged from: the report's input, or the demo's input.obj."""
        for cand in (report.get("input_path"), report.get("input")):
            if cand and Path(cand).is_absolute() and Path(cand).is_file():
                return Path(cand)
        if (self.folder / DEMO_INPUT).is_file():
            return self.folder / DEMO_INPUT
        raise InputError(f"the input {report.get('input_path') or report.get('input')!r} this folder was rigged "
                         "from is not there any more; re-rigging needs it")

    def pipeline(self, report: dict):
        """One Pipeline per weights source (loaded on first use, kept)."""
        from autorig.pipeline import Pipeline

        weights = report.get("weights") or "shipped"
        max_v = int((report.get("mesh") or {}).get("working_vertices") or 8000)
        key = (weights, max(max_v, 8000))
        if self._pipe is None or self._pipe_key != key:
            self._pipe = Pipeline(weights=None if weights == "shipped" else weights, max_vertices=key[1],
                                  threads=self.threads, reuse_mesh=True)
            self._pipe_key = key
        return self._pipe

    def warm_up(self) -> None:
        """Load the networks, the input mesh and its SDF now (a background thread at start), so
        the first re-rig takes what every later one does."""
        try:
            with self._lock:
                report = self.report()
                pipe = self.pipeline(report)
                _ = pipe.models
                pipe.voxelise(pipe.load(self.input_file(report), _up_axis(report)))
        except Exception:  # noqa: BLE001 - the first re-rig reports whatever this hit
            pass

    # ------------------------------------------------------------------ requests

    def given_from_request(self, body: dict, report: dict) -> GivenJoints:
        """``{"joints": {name: [x, y, z]}}`` (output frame) -> GivenJoints in the input's frame."""
        if not isinstance(body, dict) or not isinstance(body.get("joints"), dict):
            raise JointsFileError('expected {"joints": {"Hips": [x, y, z], ...}}')
        given = parse_joints(json.dumps(body["joints"]), source="the edited joints")
        if given.markers:
            raise JointsFileError(f"the edited joints: marker names are for --joints files, not the editor "
                                  f"({', '.join(given.markers.values())})")
        R = np.asarray(report["up_axis_rotation"], dtype=np.float64).reshape(3, 3)
        given.positions = {n: R.T @ p for n, p in given.positions.items()}
        given.source = "viewer"
        given.automatic = _automatic_of(report, R)
        return given

    def rig(self, body: dict) -> dict:
        """Re-rig the folder with the posted joints; returns a small JSON-able summary."""
        if not self._gate.acquire(blocking=False):
            raise Busy("a re-rig is already running")
        try:
            with self._lock:  # waits for the warm-up, if it is still loading
                return self._rig(body)
        finally:
            self._gate.release()

    def _rig(self, body: dict) -> dict:
        from autorig.commands.rig_folder import FILENAMES, rig_to_folder
        from autorig.io.atomic import update_dir_in_place

        t0 = time.perf_counter()
        report = self.report()
        given = self.given_from_request(body, report)
        src = self.input_file(report)
        outputs = set(report.get("outputs") or [])
        # the files the folder had, rewritten (its other files, clips of autorig animate, stay)
        formats = [f for f, name in FILENAMES.items() if name in outputs] or ["glb", "json"]
        if "json" not in formats:
            formats.append("json")
        result, written, _ = rig_to_folder(src, self.folder, formats=formats, up_axis=_up_axis(report),
                                           pipeline=self.pipeline(report), given_joints=given,
                                           title=f"{Path(report.get('input') or src).name} (edited)",
                                           write_dir=update_dir_in_place, compress=report.get("compress"))
        return {"ok": True, "seconds": round(time.perf_counter() - t0, 3), "written": written,
                "given": list(result.given_joints), "warnings": list(result.warnings)}

    def save_joints(self, body: dict) -> dict:
        """Write the posted joints as OUT/joints.json in the input's coordinates (a --joints file)."""
        from autorig.io.joints_file import write_joints_file

        report = self.report()
        given = self.given_from_request(body, report)
        if len(given.positions) != len(JOINT_NAMES):
            raise JointsFileError(f"the edited joints: all {len(JOINT_NAMES)} joints are saved, got "
                                  f"{len(given.positions)}")
        write_joints_file(self.folder / "joints.json", given.array())
        return {"ok": True, "path": "joints.json"}


def _up_axis(report: dict) -> str | None:
    return (report.get("mesh") or {}).get("up_axis") or None


def _automatic_of(report: dict, R: np.ndarray) -> np.ndarray | None:
    """(22, 3) input-frame joints of the automatic rig behind this folder, when it is known."""
    auto = report.get("automatic_joints")
    joints = report.get("joints") or {}
    try:
        if isinstance(auto, dict) and set(auto) >= set(JOINT_NAMES):
            return np.stack([R.T @ np.asarray(auto[n], dtype=np.float64) for n in JOINT_NAMES])
        if not report.get("given_joints") and set(joints) >= set(JOINT_NAMES):
            return np.stack([R.T @ np.asarray(joints[n]["posed"], dtype=np.float64) for n in JOINT_NAMES])
    except (KeyError, TypeError, ValueError):
        return None
    return None
