"""The shipped weights rig held-out characters: an anny body everywhere, a real game
character where ``../shared`` exists.

The anny body is the first test-split anny body of ``configs/data/cpu.yaml`` (anny_00006; it
is in the test split of ``configs/data/cpu_real.yaml`` too, the data the weights were
fine-tuned on), posed with 4 poses of the anatomical random sampler at the config's seed,
from its test-split pose ids. Mocap is switched off (``HERMETIC_POSES``): the poses, and so
the result, are the same on every machine, with or without ``../shared`` or Debian's BVH
clips. Measured on exactly these poses with the shipped weights (stage ``descent``, model card):
per pose 0.028, 0.029, 0.052, 0.032, mean 0.035 (stage ``refine``: 0.033; stage ``base``: 0.049).
Broken or untrained
weights land far above the bound (random initialisation scores about 0.3 heights).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import HERMETIC_POSES, REPO_ROOT

#: Measured mean MPJPE of the shipped weights on these 4 poses (0.035, model card), with margin;
#: stage ``base`` (0.049) fails it.
MPJPE_BOUND = 0.042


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
    from autorig.weights import CHECKPOINTS, OPTIONAL_CHECKPOINTS, load_default_weights

    folder = load_default_weights()
    sizes = [(folder / n).stat().st_size for n in CHECKPOINTS + OPTIONAL_CHECKPOINTS if (folder / n).is_file()]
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
    print("anny test character per-pose MPJPE:", [round(float(e), 4) for e in errs])
    assert float(np.mean(errs)) < MPJPE_BOUND, errs


#: Real test-split characters of ``configs/data/cpu_real.yaml`` (``real_characters.yaml``), with
#: the measured mean MPJPE of the shipped weights on the 4 poses below, and a bound with margin:
#: - AnimatedHuman (Mixamo rig): per pose 0.020, 0.051, 0.026, 0.030, mean 0.032 (stage ``descent``;
#:   stage ``cross``: 0.043);
#: - Formal (Ultimate Modular Women, flat-shaded: about two vertices per face): 0.046, 0.065,
#:   0.089, 0.075, mean 0.069 (stage ``cross``: 0.068; the release before it: 0.083). Built before the builder welded such
#:   meshes, its shards kept 10% of the ground-truth joints inside the legless decimated mesh; now 94%.
REAL_CHARACTERS = {
    "rig_mixamo_named__AnimatedHuman": 0.055,
    "rig_quaternius_ultimate_modular_women_glb__Formal": 0.085,
}


@pytest.fixture(scope="module", params=sorted(REAL_CHARACTERS))
def held_out_real_character(request, shared_data):
    """A real game character of the test split, built as the release data builds it
    (augmentation included), in poses of the random sampler and rest-like ones: the pose
    kinds need no BVH, so Debian's clips being installed or not changes nothing."""
    import dataclasses

    from autorig.data.build import build_character, load_config, plan_characters

    cfg = load_config(REPO_ROOT / "configs" / "data" / "cpu_real.yaml",
                      ["poses.bvh_roots=[]", "poses.mix={random: 0.5, rest: 0.5}"])
    task = next(t for t in plan_characters(cfg) if t.id == request.param)
    assert task.split == "test"
    arrays, summary = build_character(dataclasses.replace(task, poses=4), cfg)
    # the data check the builder records: the ground truth lies inside the mesh it labels
    assert summary["joints_inside"] >= 0.85, summary["joints_inside"]
    return task, arrays


def test_shipped_weights_rig_a_held_out_real_character(held_out_real_character):
    from autorig.pipeline import Pipeline

    task, a = held_out_real_character
    pipe = Pipeline(weights=None)
    keep = ~a["joint_placed"]
    errs = []
    for p in range(a["verts"].shape[0]):
        res = pipe.run((a["verts"][p].astype(np.float64), a["faces"]), up_axis="Y")
        err = np.linalg.norm(res.posed_joints - a["joints"][p], axis=-1)[keep].mean() / float(a["norm_scale"][p])
        errs.append(err)
    print(task.id, "per-pose MPJPE:", [round(float(e), 4) for e in errs], list(a["clips"]))
    assert float(np.mean(errs)) < REAL_CHARACTERS[task.id], errs
