"""FBX access through ufbx, isolated in a child process (see :mod:`autorig.io._fbx_worker`).

The functions here return plain numpy data; no ufbx object ever reaches this process.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from autorig.errors import InputError

#: Seconds the reader may take before it is treated as hung.
TIMEOUT_S = 600


def _run(path: str | Path, request: dict) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with tempfile.TemporaryDirectory(prefix="autorig_fbx_") as tmp:
        out = os.path.join(tmp, "out.npz")
        req = dict(request, path=str(path.resolve()), out=out)
        req_path = os.path.join(tmp, "req.json")
        Path(req_path).write_text(json.dumps(req))
        env = dict(os.environ)
        # The child must import this very package, wherever it is installed from.
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "autorig.io._fbx_worker", req_path],
                capture_output=True, text=True, timeout=TIMEOUT_S, env=env,
            )
        except subprocess.TimeoutExpired:
            raise InputError(f"{path}: the FBX reader did not finish within {TIMEOUT_S} s") from None
        if os.path.exists(out + ".err"):
            first = Path(out + ".err").read_text().splitlines()[0]
            raise InputError(f"{path}: cannot read FBX ({first})")
        if proc.returncode != 0 or not os.path.exists(out):
            tail = (proc.stderr or "").strip().splitlines()[-1:] or [f"exit status {proc.returncode}"]
            raise InputError(f"{path}: the FBX reader failed ({tail[0]})")
        with np.load(out, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}


def read_fbx_scene(path: str | Path, anim: bool = True, look: bool = False) -> dict[str, np.ndarray]:
    """Nodes, mesh instances (geometry, default-pose skinned positions, skin clusters),
    bind poses and, with ``anim``, every animation stack sampled at the file frame rate
    (per-node local 4x4 matrices per frame); with ``look``, per-corner UVs and colours,
    triangle materials, materials and textures. Keys are documented in the worker."""
    return _run(path, {"mode": "scene", "anim": bool(anim), "look": bool(look)})


def evaluate_fbx_posed(path: str | Path, queries: list[tuple[int, float]]) -> list[dict[str, np.ndarray]]:
    """Per query ``(stack_index, time_seconds)``: world-space skinned vertices per mesh
    instance (``inst{k}``) and node world matrices (``node_n2w``), as ufbx evaluates them."""
    data = _run(path, {"mode": "posed", "queries": [[int(s), float(t)] for s, t in queries]})
    res = []
    for qi in range(len(queries)):
        pre = f"q{qi}_"
        res.append({k[len(pre):]: v for k, v in data.items() if k.startswith(pre)})
    return res


def unit_meters(scene: dict) -> float | None:
    """Metres per unit that a :func:`read_fbx_scene` result states (its UnitScaleFactor);
    None when it states none usable."""
    u = float(scene["unit_meters"]) if "unit_meters" in scene else 0.0
    return u if u == u and 0 < u < float("inf") else None
