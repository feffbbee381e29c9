"""FBX output through Blender's own FBX exporter (``bpy``, the optional ``fbx`` extra).

Why Blender: FBX is a closed format whose only complete writers are Autodesk's SDK
(not redistributable, no wheel) and Blender's exporter, which games pipelines and
Mixamo-style tools already trust (Unity and Unreal import its files). ``bpy`` is
Blender as a Python module on PyPI, so a pip extra (``pip install -e ".[fbx]"``)
brings the real exporter with no Blender install. Hand-writing FBX (the ASCII or
binary node tree) would be a second, untested exporter with its own axis, unit,
bind-pose and take quirks.

How: the rig is first written as the same GLB ``rigged.glb`` is (skin, Mixamo names,
the look, the ``input_pose`` clip), Blender's glTF importer reads it and its FBX
exporter writes it, with textures embedded. Blender runs in a child process
(:mod:`autorig.io._blender_worker`): ``bpy`` is large, slow to import, keeps global
state and is not re-entrant, and a crash there must become one error line here.
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from autorig.errors import InputError

#: The line ``--format fbx`` fails with when ``bpy`` is missing.
FBX_EXTRA_HINT = ("--format fbx needs Blender's FBX exporter: pip install -e \".[fbx]\" (the bpy wheel, "
                  "Python 3.11)")
#: Seconds a Blender child may take before it is treated as hung.
TIMEOUT_S = 600


def bpy_available() -> bool:
    """Whether ``bpy`` can be imported (checked without importing it)."""
    try:
        return importlib.util.find_spec("bpy") is not None
    except (ValueError, ImportError):  # a stubbed or broken bpy entry in sys.modules
        return False


def require_bpy() -> None:
    """Raise :class:`InputError` with :data:`FBX_EXTRA_HINT` unless ``bpy`` is importable."""
    if not bpy_available():
        raise InputError(FBX_EXTRA_HINT)


def run_blender(task: str, timeout: float = TIMEOUT_S, **args) -> dict:
    """Run one :mod:`autorig.io._blender_worker` task in a child process; returns its JSON answer.

    Raises:
        InputError: bpy missing, the task failed (its one-line reason), a crash or a hang.
    """
    require_bpy()
    with tempfile.TemporaryDirectory(prefix="autorig_blender_") as tmp:
        req = Path(tmp) / "req.json"
        out = Path(tmp) / "out.json"
        req.write_text(json.dumps({"task": task, "out": str(out), **args}))
        env = dict(os.environ)
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            proc = subprocess.run([sys.executable, "-m", "autorig.io._blender_worker", str(req)],
                                  capture_output=True, text=True, timeout=timeout, env=env, cwd=tmp)
        except subprocess.TimeoutExpired:
            raise InputError(f"Blender did not finish the {task} task within {timeout:.0f} s") from None
        err = Path(str(out) + ".err")
        if err.exists():
            raise InputError(f"Blender {task} failed: {err.read_text().splitlines()[0]}")
        if proc.returncode != 0 or not out.exists():
            tail = [ln for ln in (proc.stderr or "").strip().splitlines() if ln.strip()][-1:] or \
                [f"exit status {proc.returncode}"]
            raise InputError(f"Blender {task} failed ({tail[0][:200]})")
        return json.loads(out.read_text())


def write_rigged_fbx(path: str | Path, result, timeout: float = TIMEOUT_S) -> dict:
    """Write ``result`` (a :class:`autorig.stages.RigResult`) as an FBX: the T-pose mesh
    with its look (textures embedded), the 22 joints with Mixamo names, the skin, and
    the ``input_pose`` take, in the input's file units and stating that unit
    (``result.unit_meters``; metres when the input has none). Returns what the exporter
    reported (objects, take names).
    """
    import numpy as np

    from autorig.io.gltf import write_rigged_glb
    from autorig.io.materials import look_normals

    path = Path(path)
    require_bpy()
    with tempfile.TemporaryDirectory(prefix="autorig_fbx_out_") as tmp:
        glb = Path(tmp) / "rigged.glb"
        # Blender's FBX exporter drops a take whose frame range is empty, so the one-frame
        # input pose is held for one more frame.
        clip = {"name": "input_pose", "times": np.array([0.0, 1.0 / 30.0]),
                "local_rot": np.repeat(result.local_rot[None], 2, axis=0),
                "root_pos": np.repeat(result.posed_joints[None, 0], 2, axis=0)}
        write_rigged_glb(glb, result.unposed_verts, result.faces, result.weights, result.bind_joints,
                         animations=[clip], look=getattr(result, "look", None), normals=look_normals(result))
        tmp_fbx = Path(tmp) / "rigged.fbx"
        # FBX states its unit, so the file keeps the input's (a centimetre FBX in, a centimetre
        # FBX out); a unitless input is taken as metres, as for the GLB.
        info = run_blender("glb_to_fbx", timeout=timeout, glb=str(glb), fbx=str(tmp_fbx), take="input_pose",
                           unit_meters=getattr(result, "unit_meters", None) or 1.0)
        if not tmp_fbx.is_file():
            raise InputError("Blender wrote no FBX file")
        data = tmp_fbx.read_bytes()
    from autorig.io.atomic import atomic_write_bytes

    atomic_write_bytes(path, data)
    return info


def inspect_in_blender(path: str | Path, frames: list[float] | None = None, action: str | None = None,
                       timeout: float = TIMEOUT_S) -> dict:
    """Import ``path`` (GLB/glTF/FBX) with Blender's own importer and report what it sees.

    Returns a dict with ``bones`` (armature bone names), ``meshes`` (per mesh object:
    name, vertex count, UV layer names, material names), ``materials``, ``images``
    (name, packed byte count), ``actions`` (name, frame range) and, for each frame in
    ``frames`` (with ``action`` playing), ``deformed``: the armature-deformed vertices
    of every mesh object concatenated (frames count from the action's first frame; bone
    display shapes the glTF importer adds are left out), in world space converted back to Y up
    (Blender is Z up: ``(x, y, z)_blender = (x, -z, y)``), as nested lists.
    """
    return run_blender("inspect", timeout=timeout, path=str(path), frames=list(frames or []), action=action)
