"""The networks and checkpoint loading.

``load_model(path_or_state)`` reads an autorig checkpoint with
``torch.load(weights_only=True)``, rebuilds the network named in it from the saved
config's ``model`` section, loads the weights and returns it in **eval mode**
(BatchNorm running statistics, no dropout). A JointNet also gets ``decode``: the
saved config's ``decode`` section (how its heatmaps are read; see
:func:`autorig.models.joint_decode.decode_joints`). ``load_jointnet`` / ``load_rotnet`` /
``load_skinnet`` / ``load_facingnet`` do the same and check the checkpoint holds that
network. FacingNet (:mod:`autorig.models.facingnet`) is the optional fourth: the facing
the skeleton decoder names left and right by; RefineNet (:mod:`autorig.models.refinenet`) the
optional fifth: an offset for every decoded joint, read off the SDF around it; FrontNet
(:mod:`autorig.models.frontnet`) the optional sixth: whether a decoded skeleton's labelled front is
the body's front, which decides a labelled-sides reading's half turn.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

NETS = ("jointnet", "rotnet", "skinnet", "facingnet", "refinenet", "frontnet")


def build_model(net: str, cfg_model: dict) -> torch.nn.Module:
    if net == "jointnet":
        from .jointnet import build_jointnet

        return build_jointnet(cfg_model)
    if net == "rotnet":
        from .rotnet import build_rotnet

        return build_rotnet(cfg_model)
    if net == "skinnet":
        from .skinnet import build_skinnet

        return build_skinnet(cfg_model)
    if net == "facingnet":
        from .facingnet import build_facingnet

        return build_facingnet(cfg_model)
    if net == "refinenet":
        from .refinenet import build_refinenet

        return build_refinenet(cfg_model)
    if net == "frontnet":
        from .frontnet import build_frontnet

        return build_frontnet(cfg_model)
    raise ValueError(f"unknown network {net!r} (expected one of {NETS})")


def _state(path_or_state: Any, map_location) -> dict:
    if isinstance(path_or_state, dict):
        return path_or_state
    from autorig.train.checkpoint import load_checkpoint

    return load_checkpoint(Path(path_or_state), map_location=map_location)


def load_model(path_or_state: Any, net: str | None = None, map_location: str | torch.device = "cpu") -> torch.nn.Module:
    """Rebuild a network from a checkpoint (path or already-loaded dict), in eval mode."""
    from autorig.errors import InputError

    state = _state(path_or_state, map_location)
    saved = state.get("net")
    if saved not in NETS:
        raise InputError(f"checkpoint does not name a known network (net={saved!r})")
    if net is not None and saved != net:
        raise InputError(f"checkpoint holds a {saved}, not a {net}")
    model = build_model(saved, state["config"]["model"])
    model.load_state_dict(state["model"])
    if saved == "jointnet":
        # older checkpoints have no method: they were all decoded by argmax
        model.decode = {"method": "argmax", **dict(state["config"].get("decode") or {})}
    if saved == "rotnet":
        # the test-time symmetry views (autorig.models.rotnet.rotations_over_views); older: one view
        model.predict = dict(state["config"].get("predict") or {})
    model.to(map_location)
    model.eval()
    return model


def load_jointnet(path_or_state, map_location="cpu"):
    return load_model(path_or_state, "jointnet", map_location)


def load_rotnet(path_or_state, map_location="cpu"):
    return load_model(path_or_state, "rotnet", map_location)


def load_skinnet(path_or_state, map_location="cpu"):
    return load_model(path_or_state, "skinnet", map_location)


def load_facingnet(path_or_state, map_location="cpu"):
    return load_model(path_or_state, "facingnet", map_location)


def load_refinenet(path_or_state, map_location="cpu"):
    return load_model(path_or_state, "refinenet", map_location)


def load_frontnet(path_or_state, map_location="cpu"):
    return load_model(path_or_state, "frontnet", map_location)
