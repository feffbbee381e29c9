"""Checkpoints that ``torch.load(weights_only=True)`` can read.

Everything stored is a tensor or a YAML-like primitive (dict / list / str / int /
float / bool / None): model, optimizer and scheduler state dicts, step and epoch,
the python / numpy / torch RNG states (converted to tensors and ints), the resolved
config, the git revision and the data manifest hash. Writes are atomic (temp file
in the same folder, then ``os.replace``), so a killed run never leaves a truncated
``last.pt``.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch


# ------------------------------------------------------------------------ RNG states

def rng_state() -> dict:
    py_version, py_state, py_gauss = random.getstate()
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state(legacy=True)
    out = {
        "python": {"version": int(py_version), "state": torch.tensor(py_state, dtype=torch.int64),
                   "gauss": None if py_gauss is None else float(py_gauss)},
        "numpy": {"name": str(np_name), "keys": torch.from_numpy(np_keys.astype(np.int64)), "pos": int(np_pos),
                  "has_gauss": int(np_has_gauss), "gauss": float(np_gauss)},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        out["cuda"] = [s for s in torch.cuda.get_rng_state_all()]
    return out


def set_rng_state(state: dict) -> None:
    py = state["python"]
    random.setstate((py["version"], tuple(int(x) for x in py["state"].tolist()), py["gauss"]))
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ------------------------------------------------------------------------ provenance

def git_revision(repo: str | Path | None = None) -> str:
    """``git rev-parse HEAD`` of the source tree (``+dirty`` when modified), or ``unknown``."""
    repo = Path(repo) if repo else Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, timeout=10)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def manifest_hash(data_root: "str | Path | list | tuple | None") -> str:
    """The dataset's content hash from ``manifest.json`` (its own ``content_hash`` /
    ``hash`` field when present, else the SHA-256 of the manifest file), or ``none``.

    Several roots (a training set read from more than one dataset folder): ``sha256:`` of their
    hashes in order, one per line; a list of one root is that root's hash."""
    if isinstance(data_root, (list, tuple)):
        if len(data_root) == 1:
            return manifest_hash(data_root[0])
        joined = "\n".join(manifest_hash(r) for r in data_root)
        return "sha256:" + hashlib.sha256(joined.encode()).hexdigest()
    if not data_root:
        return "none"
    p = Path(data_root) / "manifest.json"
    if not p.is_file():
        return "none"
    raw = p.read_bytes()
    try:
        m = json.loads(raw)
        for key in ("content_hash", "hash", "sha256"):
            if isinstance(m.get(key), str):
                return m[key]
    except (ValueError, AttributeError):
        pass
    return "sha256:" + hashlib.sha256(raw).hexdigest()


# ------------------------------------------------------------------------ save / load

def _check_primitive(obj: Any, where: str = "checkpoint") -> None:
    """Refuse anything weights_only loading would reject, at save time rather than load time."""
    if obj is None or isinstance(obj, (bool, int, float, str, torch.Tensor)):
        return
    if isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_primitive(v, f"{where}[{i}]")
        return
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, (str, int)):
                raise TypeError(f"{where}: key {k!r} is not str/int")
            _check_primitive(v, f"{where}.{k}")
        return
    if isinstance(obj, torch.Size):
        return
    raise TypeError(f"{where}: {type(obj).__name__} cannot go in a weights_only checkpoint")


def save_checkpoint(path: str | Path, state: dict) -> Path:
    """Atomically write ``state`` (tensors and primitives only) to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _check_primitive(state)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


#: how the error lines name each network's checkpoints
NET_NAMES = {"jointnet": "JointNet", "rotnet": "RotNet", "skinnet": "SkinNet", "facingnet": "FacingNet",
             "refinenet": "RefineNet", "frontnet": "FrontNet"}


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu", net: str | None = None) -> dict:
    """A checkpoint's state (``weights_only``). With ``net``, a checkpoint of another network is
    refused (InputError "... is not a JointNet checkpoint")."""
    from autorig.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # corrupt or foreign file: one clear line, not a traceback
        raise InputError(f"{path}: not a readable autorig checkpoint ({type(e).__name__}: {e})") from None
    if net is not None and (not isinstance(state, dict) or state.get("net") != net):
        raise InputError(f"{path} is not a {NET_NAMES.get(net, net)} checkpoint")
    return state


def make_state(*, net: str, model, optimizer=None, scheduler=None, scaler=None, step: int, epoch: int,
               epoch_step: int = 0, config: dict, best_metric: float | None = None, metrics: dict | None = None,
               data_root: str | None = None) -> dict:
    """Everything needed to resume or to rebuild the model, as weights_only-safe types."""
    from .runtime import unwrap

    state = {
        "format": "autorig-checkpoint-1",
        "net": net,
        "model": unwrap(model).state_dict(),
        "step": int(step),
        "epoch": int(epoch),
        "epoch_step": int(epoch_step),
        "config": config,
        "git_revision": git_revision(),
        "data_manifest_hash": manifest_hash(data_root),
        "rng": rng_state(),
        "best_metric": None if best_metric is None else float(best_metric),
        "metrics": {k: float(v) for k, v in (metrics or {}).items()},
    }
    if optimizer is not None:
        state["optimizer"] = optimizer.state_dict()
    if scheduler is not None:
        state["scheduler"] = scheduler.state_dict()
    if scaler is not None and scaler.is_enabled():
        state["scaler"] = scaler.state_dict()
    return state
