"""The pipeline's overlap (``Pipeline(overlap=True)``, the default) changes nothing but time.

Its helper thread computes SkinNet's neighbour tables, the weight transfer's closest
points and the mirrored half of JointNet's test-time views; each piece must equal
what the sequential code computes, bit for bit, and so must a whole rig.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import torch

from _rig_helpers import humanoid, tiny_weights


def test_transfer_geometry_equals_transfer_weights():
    from autorig.geometry.mesh_ops import decimate, transfer_weights
    from autorig.geometry.mesh_ops import apply_transfer, transfer_geometry

    c = humanoid("walk", n=3000)
    wv, wf = decimate(c.verts, c.faces, 1500)
    rng = np.random.default_rng(0)
    W = rng.dirichlet(np.ones(22), size=len(wv))
    pts = np.concatenate([c.verts, c.verts[:50] + rng.normal(0, 0.05, (50, 3))])  # on and off the surface
    corners, bary = transfer_geometry(wv, wf, pts)
    assert np.array_equal(apply_transfer(corners, bary, W), transfer_weights(wv, wf, W, pts))
    assert apply_transfer(*transfer_geometry(wv, wf, np.zeros((0, 3))), W).shape == (0, 22)


def test_overlapped_tta_is_bit_identical():
    from autorig.models.jointnet import JointNet, tta_logits
    from autorig.models.jointnet import tta_logits_overlapped

    torch.manual_seed(0)
    net = JointNet(resolution=16, channels=4, stacks=1, depth=1, stem="strided").eval()
    x = torch.randn(1, 1, 16, 16, 16)
    with ThreadPoolExecutor(1) as pool, torch.inference_mode():
        a = tta_logits_overlapped(net, x, pool)
        b = tta_logits(net, x)
    assert a.shape == b.shape and torch.equal(a, b)


@pytest.fixture(scope="module")
def models():
    from autorig.pipeline import Models

    m = Models.load(tiny_weights(), "cpu")
    m.jointnet.decode = {**(getattr(m.jointnet, "decode", None) or {}), "tta": True}  # exercise the threaded views
    return m


def test_a_rig_is_the_same_with_and_without_overlap(models):
    from autorig.pipeline import Pipeline

    c = humanoid("crouch", n=3000, yaw=30.0)
    runs = [Pipeline(weights=models, max_vertices=1200, overlap=o).run((c.verts, c.faces), up_axis="Y")
            for o in (True, False)]
    assert runs[0].stats.working_vertices < len(c.verts)  # decimated: the transfer path ran
    for k in ("posed_joints", "global_rot", "bind_joints", "weights", "unposed_verts"):
        assert np.array_equal(getattr(runs[0], k), getattr(runs[1], k)), k
    assert runs[0].warnings == runs[1].warnings
