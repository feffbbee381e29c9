"""The shipped weights rig a held-out generated character.

The character is the first test-split anny body of ``configs/data/cpu.yaml`` (the data the
weights trained on, so it is held out by the builder's character split), posed with 4 poses
of the anatomical random sampler at the config's seed, from its test-split pose ids. Mocap is
switched off (``HERMETIC_POSES``): the poses, and so the result, are the same on every machine,
with or without ``../shared`` or Debian's BVH clips. Measured on exactly these poses (model
card, "Accuracy by pose source"): per pose 0.108, 0.025, 0.041, 0.021, mean 0.049; the bound
leaves a margin for other CPUs and libraries. Broken or untrained weights land far above it
(random initialisation scores about 0.3 character heights; the previous release, with
per-heatmap argmax, about 0.11 on the test split).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import HERMETIC_POSES, REPO_ROOT

#: Measured mean MPJPE of the shipped weights on these 4 poses (0.049, model card), with margin.
MPJPE_BOUND = 0.07


@pytest.fixture(scope="module")
def held_out_character():
    pytest.importorskip("anny")
    from autorig.data.build import build_character, load_config, plan_characters

    cfg = load_config(REPO_ROOT / "configs" / "data" / "cpu.yaml", ["poses.per_character=4"] + HERMETIC_POSES)
    task = next(t for t in plan_characters(cfg) if t.split == "test" and t.kind == "anny")
    arrays, _ = build_character(task, cfg)
    assert all(str(c).startswith("random:") for c in arrays["clips"])  # no mocap, from any folder
    return task, arrays


def test_shipped_weights_are_complete_and_small():
    from autorig.weights import CHECKPOINTS, load_default_weights

    folder = load_default_weights()
    sizes = [(folder / n).stat().st_size for n in CHECKPOINTS]
    assert sum(sizes) < 30e6


def test_shipped_weights_rig_a_held_out_character(held_out_character):
    from autorig.pipeline import Pipeline

    task, a = held_out_character
    assert task.split == "test" and task.id == "anny_00006"
    pipe = Pipeline(weights=None)
    errs = []
    for p in range(a["verts"].shape[0]):
        res = pipe.run((a["verts"][p].astype(np.float64), a["faces"]), up_axis="Y")
        assert res.weights.shape == (a["verts"].shape[1], 22)
        np.testing.assert_allclose(res.weights.sum(1), 1.0, atol=1e-5)
        err = np.linalg.norm(res.posed_joints - a["joints"][p], axis=-1).mean() / float(a["norm_scale"][p])
        errs.append(err)
    assert float(np.mean(errs)) < MPJPE_BOUND, errs
