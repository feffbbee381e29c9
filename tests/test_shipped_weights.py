"""The shipped weights rig held-out characters: an anny body everywhere, a real game
character where ``../shared`` exists.

The anny body is the first test-split anny body of ``configs/data/cpu.yaml`` (anny_00006; it
is in the test split of ``configs/data/cpu_real.yaml`` too, the data the weights were
fine-tuned on), posed with 4 poses of the anatomical random sampler at the config's seed,
from its test-split pose ids. Mocap is switched off (``HERMETIC_POSES``): the poses, and so
the result, are the same on every machine, with or without ``../shared`` or Debian's BVH
clips. Measured on exactly these poses with the shipped weights (stage ``frontnet``: stage ``more``'s JointNet,
RefineNet's offsets and FrontNet's choice of reading; model card): per pose 0.016, 0.027, 0.044, 0.046, mean
0.033 (stage ``refinenet``, without FrontNet: 0.035; ``draws_skin``, without RefineNet: 0.039; ``jitter``: 0.036;
``sides``: 0.038; ``descent``: 0.035; ``base``: 0.049).
Broken or untrained
weights land far above the bound (random initialisation scores about 0.3 heights).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import HERMETIC_POSES, REPO_ROOT

#: Measured mean MPJPE of the shipped weights on these 4 poses (0.033, model card), with margin;
#: stage ``draws_skin`` (0.039) and ``base`` (0.049) fail it.
MPJPE_BOUND = 0.038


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


#: Real test-split characters of ``configs/data/cpu_real.yaml`` and ``cpu_all.yaml``
#: (``real_characters.yaml``), with the measured mean MPJPE of the shipped weights on the 4 poses
#: below, and a bound with margin:
#: - AnimatedHuman (Mixamo rig): per pose 0.023, 0.063, 0.022, 0.022, mean 0.032 (stage ``frontnet``;
#:   ``refinenet``: 0.031; ``more``: 0.032; ``jitter``: 0.029; ``sides``: 0.030; ``descent``: 0.032);
#: - Formal (Ultimate Modular Women, flat-shaded: about two vertices per face): 0.046, 0.042,
#:   0.047, 0.060, mean 0.049 (stage ``frontnet``; ``refinenet``: 0.047; ``more``: 0.053; ``jitter``: 0.055;
#:   ``sides``: 0.055; ``descent``: 0.069). Built before the builder welded such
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


#: The most common upload: a body in its exact T-pose or A-pose (40 degrees), at any yaw. Two held-out
#: anny bodies of the test split of ``configs/data/cpu_all.yaml`` (the data the labelled-sides JointNet
#: was trained on; one stylised, one not), 4 poses each, exact T- or A-poses drawn by the rest-pose
#: source (3 T, 5 A) at the builder's random yaw. Measured with the shipped weights (stage ``frontnet``, as
#: ``refinenet``) on exactly these 8 meshes: 0.017, 0.016, 0.016, 0.018, 0.006, 0.005, 0.006, 0.006, mean 0.011,
#: and no pair collapsed (stage ``more``, without RefineNet: mean 0.020; ``jitter``: 0.019; ``sides``: 0.019, none
#: collapsed); the bound adds a margin that the release before fails. Stage ``descent`` (unlabelled pairs)
#: scored a mean of 0.020 but collapsed the clavicles on 7 of the 8, which is what the first assertion catches.
REST_POSE_BODIES = ("anny_00006", "anny_00026")
REST_MPJPE_BOUND = 0.015


@pytest.fixture(scope="module")
def rest_pose_bodies():
    pytest.importorskip("anny")
    from autorig.data.build import build_character, load_config, plan_characters

    cfg = load_config(REPO_ROOT / "configs" / "data" / "cpu_all.yaml",
                      ["poses.per_character=4", "poses.mix={rest: 1.0}", "poses.rest_kinds={tpose: 1, apose: 1}",
                       "poses.rest_exact=1.0", "poses.tilt_prob=0"] + HERMETIC_POSES)
    out = []
    for task in plan_characters(cfg):
        if task.id in REST_POSE_BODIES:
            assert task.split == "test" and task.kind == "anny"
            arrays, _ = build_character(task, cfg)
            assert all(str(c).startswith(("rest:tpose", "rest:apose")) for c in arrays["clips"])
            out.append((task, arrays))
    assert len(out) == len(REST_POSE_BODIES)
    return out


def test_shipped_weights_keep_pairs_apart_on_t_and_a_poses(rest_pose_bodies):
    """No clavicle, hip, foot or hand pair closer than half its true distance (the evaluator's
    ``pairs collapsed``), on every one of the 8 meshes; and the MPJPE bound."""
    from autorig.evaluate.metrics import COLLAPSE_PAIRS, collapsed_pairs
    from autorig.pipeline import Pipeline
    from autorig.skeleton import JOINT_NAMES

    pipe = Pipeline(weights=None)
    errs, collapsed = [], []
    for task, a in rest_pose_bodies:
        for p in range(a["verts"].shape[0]):
            res = pipe.run((a["verts"][p].astype(np.float64), a["faces"]), up_axis="Y")
            gt = a["joints"][p]
            errs.append(np.linalg.norm(res.posed_joints - gt, axis=-1).mean() / float(a["norm_scale"][p]))
            bad = collapsed_pairs(res.posed_joints, gt)
            collapsed += [f"{task.id} {a['clips'][p]}: {JOINT_NAMES[i]}-{JOINT_NAMES[j]}"
                          for (i, j), b in zip(COLLAPSE_PAIRS, bad) if b]
    print("T/A-pose per-mesh MPJPE:", [round(float(e), 4) for e in errs])
    assert not collapsed, collapsed
    assert float(np.mean(errs)) < REST_MPJPE_BOUND, errs
