"""The dataset builder on configs/data/tiny.yaml: format, ground truth, splits, determinism, resume."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from autorig.skeleton import NUM_BONES, NUM_JOINTS, PARENTS
from conftest import HERMETIC_POSES

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "configs" / "data" / "tiny.yaml"

DTYPES = {
    "faces": np.int32, "edges": np.int32, "weights": np.float32, "rest_verts": np.float32,
    "rest_joints": np.float32, "verts": np.float32, "joints": np.float32, "rotations": np.float32,
    "sdf": np.float16, "grid_origin": np.float32, "voxel_size": np.float32, "bone_dist": np.float16,
    "norm_scale": np.float32, "norm_offset": np.float32, "char_height": np.float32, "frames": np.int32,
    "stylised": np.bool_,
}


def _shards(root: Path) -> list[Path]:
    from autorig.data.dataset import SPLITS, list_shards

    return [p for s in SPLITS for p in list_shards(root, s)]


def test_tiny_manifest(tiny_dataset):
    from autorig.data.build import content_hash
    from autorig.data.dataset import load_manifest

    m = load_manifest(tiny_dataset)
    assert m["failed"] == {}
    assert m["total"]["characters"] == 6 and m["total"]["samples"] == 18
    assert m["content_hash"] == content_hash(tiny_dataset)
    assert "anny" in m["sources"] and m["sources"]["anny"]["licences"]
    assert 0.0 < m["stylised_fraction"]["characters"] < 1.0
    assert m["config"]["name"] == "tiny"
    assert len(_shards(tiny_dataset)) == 6


def test_shard_format(tiny_dataset):
    from autorig.data.dataset import SHARD_KEYS, load_shard

    for path in _shards(tiny_dataset):
        d = load_shard(path)
        assert set(SHARD_KEYS) <= set(d)
        P = d["verts"].shape[0]
        V = d["rest_verts"].shape[0]
        R = d["sdf"].shape[-1]
        assert P == 3 and V <= 1500 and R == 64
        for k, dt in DTYPES.items():
            assert d[k].dtype == dt, k
        assert d["verts"].shape == (P, V, 3) and d["joints"].shape == (P, NUM_JOINTS, 3)
        assert d["rotations"].shape == (P, NUM_JOINTS, 3, 3)
        assert d["sdf"].shape == (P, R, R, R) and d["bone_dist"].shape == (P, V, NUM_BONES)
        assert d["weights"].shape == (V, NUM_JOINTS) and d["faces"].max() < V
        assert str(d["character"]) == path.stem and d["clips"].shape == (P,)
        e = d["edges"]
        assert (e[:, 0] < e[:, 1]).all() and len(np.unique(e, axis=0)) == len(e)
        # Weights are a partition of unity.
        np.testing.assert_allclose(d["weights"].sum(1), 1.0, atol=1e-5)
        assert (d["weights"] >= 0).all()
        # Network frame: bbox centred in x/z, feet at 0, largest extent 1.
        for p in range(P):
            v = d["verts"][p].astype(np.float64)
            lo, hi = v.min(0), v.max(0)
            assert lo[1] == pytest.approx(0.0, abs=1e-5)
            assert (hi - lo).max() == pytest.approx(1.0, abs=1e-5)
            assert abs(lo[0] + hi[0]) < 1e-5 and abs(lo[2] + hi[2]) < 1e-5
        # Rotations are rotations.
        Rm = d["rotations"].astype(np.float64)
        np.testing.assert_allclose(Rm @ np.swapaxes(Rm, -1, -2), np.broadcast_to(np.eye(3), Rm.shape), atol=1e-5)
        assert np.isfinite(d["bone_dist"].astype(np.float32)).all()


def test_posed_mesh_is_lbs_of_the_bind_mesh(tiny_dataset):
    """verts, rest_verts, weights, rotations and joints agree exactly under the design's LBS."""
    from autorig.data.dataset import load_shard
    from autorig.geometry.kinematics import bind_joints_from_pose, lbs, lbs_matrices

    for path in _shards(tiny_dataset)[:3]:
        d = load_shard(path)
        b = d["rest_joints"].astype(np.float64)
        for p in range(d["verts"].shape[0]):
            s, o = float(d["norm_scale"][p]), d["norm_offset"][p].astype(np.float64)
            joints = d["joints"][p] / s + o  # back to the bind frame's units
            G = d["rotations"][p].astype(np.float64)
            # The posed skeleton has the bind skeleton's bone lengths.
            bb = np.asarray(bind_joints_from_pose(joints, G, list(PARENTS)))
            np.testing.assert_allclose(bb - bb[0], b - b[0], atol=2e-4)
            v = np.asarray(lbs(d["rest_verts"].astype(np.float64), d["weights"].astype(np.float64),
                               lbs_matrices(G, joints, b)))
            np.testing.assert_allclose(v, d["verts"][p] / s + o, atol=2e-4)
            # The stored character height is the bind height (1).
            assert float(d["char_height"]) == 1.0


def test_joints_inside_the_posed_mesh(tiny_dataset):
    from autorig.data.dataset import load_shard
    from autorig.geometry.voxel import GridSpec, SDFGrid

    inside = near = total = 0
    for path in _shards(tiny_dataset):
        d = load_shard(path)
        R = d["sdf"].shape[-1]
        own = 0
        for p in range(d["verts"].shape[0]):
            grid = SDFGrid(values=d["sdf"][p].astype(np.float32),
                           spec=GridSpec(origin=d["grid_origin"][p], voxel_size=float(d["voxel_size"][p]),
                                         resolution=R))
            vox = np.asarray(grid.sample(d["joints"][p].astype(np.float64))) / float(d["voxel_size"][p])
            inside += int((vox < 0).sum())
            own += int((vox < 0).sum())
            near += int((vox < 0.25).sum())
            total += vox.size
        # the builder's own count of it, in the shard's summary
        summary = json.loads((tiny_dataset / ".summaries" / f"{path.stem}.json").read_text())
        assert summary["joints_inside"] == pytest.approx(own / d["joints"][:, :, 0].size, abs=1e-4)
    assert total == 18 * NUM_JOINTS
    # Toe, hand and forearm joints lie on the surface of parts 1-2 voxels thick, so some sample a
    # hair outside (measured: 373/396 strictly inside, all but one within 0.1 voxel); a misplaced
    # joint lies voxels outside.
    assert inside / total >= 0.9 and near / total >= 0.97, f"{inside} inside, {near} within 0.25 voxel of {total}"


def test_splits_disjoint_in_characters_and_clips(tiny_dataset):
    from autorig.data.dataset import SPLITS, list_shards, load_manifest, load_shard
    from autorig.data.poses import split_of

    m = load_manifest(tiny_dataset)
    chars = {s: {p.stem for p in list_shards(tiny_dataset, s)} for s in SPLITS}
    clips = {s: set() for s in SPLITS}
    for s in SPLITS:
        for p in list_shards(tiny_dataset, s):
            clips[s].update(str(c) for c in load_shard(p, ["clips"])["clips"])
        assert sorted(chars[s]) == m["splits"][s]["characters"]
        assert sorted(clips[s]) == m["splits"][s]["clips"]
    assert all(chars[s] for s in SPLITS)
    fr = m["pose_sources"]["clip_split_fractions"]
    for a in SPLITS:
        for c in clips[a]:
            assert split_of(c, fr, m["config"]["poses"].get("clip_split_seed", 0)) == a
        for b in SPLITS:
            if a < b:
                assert not chars[a] & chars[b]
                assert not clips[a] & clips[b]


def test_same_seed_gives_identical_shards(tiny_dataset, tmp_path):
    """Rebuild the first two planned characters in-process with one worker: byte-identical files."""
    from autorig.data.build import build_dataset, load_config, plan_characters

    cfg = load_config(TINY, HERMETIC_POSES)  # as tiny_dataset was built
    build_dataset(cfg, tmp_path, workers=1, progress=False, limit=2)
    tasks = plan_characters(cfg)[:2]
    for t in tasks:
        a = (tiny_dataset / t.split / f"{t.id}.npz").read_bytes()
        b = (tmp_path / t.split / f"{t.id}.npz").read_bytes()
        assert a == b, t.id
    # and a different seed changes them
    other = load_config(TINY, HERMETIC_POSES + ["seed=1"])
    build_dataset(other, tmp_path / "seed1", workers=1, progress=False, limit=1)
    t1 = plan_characters(other)[0]
    (same_id,) = tiny_dataset.glob(f"*/{t1.id}.npz")
    assert (tmp_path / "seed1" / t1.split / f"{t1.id}.npz").read_bytes() != same_id.read_bytes()


def test_split_subset_build_writes_the_full_builds_shards(tiny_dataset, tmp_path):
    """``splits=("val",)`` writes exactly the full build's val shards, byte for byte, and nothing
    of the other splits; an unknown split name is refused before anything is built."""
    from autorig.data.build import build_dataset, load_config, plan_characters

    cfg = load_config(TINY, HERMETIC_POSES)
    m = build_dataset(cfg, tmp_path, workers=1, progress=False, splits=("val",))
    want = sorted(t.id for t in plan_characters(cfg) if t.split == "val")
    assert want and sorted(p.stem for p in (tmp_path / "val").glob("*.npz")) == want
    assert not list((tmp_path / "train").glob("*.npz")) and not list((tmp_path / "test").glob("*.npz"))
    for i in want:
        assert (tmp_path / "val" / f"{i}.npz").read_bytes() == (tiny_dataset / "val" / f"{i}.npz").read_bytes(), i
    assert m["counts"]["train"]["samples"] == 0 and m["counts"]["val"]["characters"] == len(want)
    with pytest.raises(ValueError, match="unknown split"):
        build_dataset(cfg, tmp_path / "bad", workers=1, progress=False, splits=("valid",))
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="none given"):
        build_dataset(cfg, tmp_path / "bad", workers=1, progress=False, splits=())


def test_missing_bvh_root_is_reported_not_silent(tmp_path, capsys):
    """A configured mocap folder that is absent is named on stderr and in the manifest's pose sources."""
    from autorig.data.build import describe_pose_sources, load_config

    gone = tmp_path / "no_such_motion"
    info = describe_pose_sources(load_config(TINY, [f"poses.bvh_roots=[{gone}]"]))
    assert info["bvh_roots_missing"] == [str(gone)]
    assert info["bvh_files"] == [] and not any(v["mocap_frames"] for v in info["splits"].values())
    assert str(gone) in capsys.readouterr().err
    # a config without mocap has nothing to miss
    assert describe_pose_sources(load_config(TINY, HERMETIC_POSES))["bvh_roots_missing"] == []


def test_mocap_poses_come_from_the_named_bvh_root(shared_data):
    """With the CMU clips of ../shared named explicitly, a character's poses are mocap frames of its split."""
    pytest.importorskip("anny")
    from autorig.data.build import build_character, describe_pose_sources, load_config, plan_characters
    from autorig.data.poses import split_of

    cmu = shared_data / "motion" / "cmu"
    cfg = load_config(TINY, [f"poses.bvh_roots=[{cmu}]", "poses.mocap_fraction=1", "poses.per_character=2",
                             "sdf.resolution=24", "mesh.max_vertices=800"])
    info = describe_pose_sources(cfg)
    assert info["bvh_roots_missing"] == [] and info["bvh_files"]
    task = plan_characters(cfg)[0]
    assert info["splits"][task.split]["mocap_frames"] > 0
    shard, _ = build_character(task, cfg)
    clips = [str(c) for c in shard["clips"]]
    assert len(clips) == 2 and all(c.startswith("bvh:") for c in clips), clips
    fr = info["clip_split_fractions"]
    assert all(split_of(c, fr, cfg["poses"].get("clip_split_seed", 0)) == task.split for c in clips)


def test_write_npz_is_reproducible_and_loadable(tmp_path):
    from autorig.data.build import write_npz
    from autorig.data.dataset import load_shard

    arrays = {"a": np.arange(10, dtype=np.float32), "s": np.array("name"), "c": np.array(["x", "yy"])}
    write_npz(tmp_path / "1.npz", arrays)
    time.sleep(1.1)  # zip timestamps have 2-second resolution; np.savez would differ across this
    write_npz(tmp_path / "2.npz", arrays)
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    d = load_shard(tmp_path / "1.npz")
    np.testing.assert_array_equal(d["a"], arrays["a"])
    assert str(d["s"]) == "name" and list(d["c"]) == ["x", "yy"]
    assert not list(tmp_path.glob(".*tmp*"))


def test_killed_build_resumes(tmp_path):
    """Kill a build after its first shard, rerun it: it completes and keeps the finished shard."""
    pytest.importorskip("anny")
    out = tmp_path / "ds"
    cmd = [sys.executable, str(REPO / "scripts" / "build_dataset.py"), "--config", str(TINY), "--out", str(out),
           "--workers", "1", "--no-progress", "characters.sources.0.count=3", "poses.bvh_roots=[]"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    first = None
    deadline = time.time() + 240
    try:
        while time.time() < deadline and proc.poll() is None:
            done = [p for p in out.glob("*/*.npz")]
            if done:
                first = done[0]
                break
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert first is not None, "no shard appeared"
    assert not (out / "manifest.json").exists() or len(list(out.glob("*/*.npz"))) < 3
    stamp = first.stat().st_mtime_ns
    done_before = {p.name for p in out.glob("*/*.npz")}
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["characters"] == 3 and summary["failed"] == 0
    assert first.stat().st_mtime_ns == stamp  # skipped, not rebuilt
    assert done_before <= {p.name for p in out.glob("*/*.npz")}
    assert len(list(out.glob("*/*.npz"))) == 3
    assert not list(out.rglob(".*.tmp*"))


def test_resume_rebuilds_rigged_shards_of_the_unwelded_builder(tmp_path, capsys):
    """A rigged shard whose summary predates the welding fix (no ``builder``, no ``joints_inside``)
    is rebuilt on resume, byte-identical to a fresh build; the other shards are skipped, and an
    anny shard with such a summary is kept (welding changes nothing in anny meshes)."""
    pytest.importorskip("anny")
    from autorig.data.build import BUILDER_VERSION, _stale, build_dataset

    cfg = _mixamo_layout_cfg(tmp_path / "mixamo", 2)
    out = tmp_path / "ds"
    build_dataset(cfg, out, workers=1, progress=False)
    shards = {p.stem: p for p in out.glob("*/*.npz")}
    assert sorted(shards) == ["mixamo_char0", "mixamo_char1"]
    sums = {k: out / ".summaries" / f"{k}.json" for k in shards}
    assert all(json.loads(p.read_text())["builder"] == BUILDER_VERSION for p in sums.values())
    fresh = shards["mixamo_char0"].read_bytes()
    old = json.loads(sums["mixamo_char0"].read_text())
    for key in ("builder", "joints_inside"):
        del old[key]
    sums["mixamo_char0"].write_text(json.dumps(old))
    shards["mixamo_char0"].write_bytes(b"unwelded")           # what the old builder left
    kept = shards["mixamo_char1"].stat().st_mtime_ns
    capsys.readouterr()
    m = build_dataset(cfg, out, workers=1, progress=False)
    assert "rebuilding 1 rigged shards" in capsys.readouterr().err
    assert shards["mixamo_char0"].read_bytes() == fresh
    assert shards["mixamo_char1"].stat().st_mtime_ns == kept
    assert m["total"]["characters"] == 2 and "joints_inside" in json.loads(sums["mixamo_char0"].read_text())
    assert not _stale({**old, "source_kind": "anny"}) and _stale(old)


def test_sample_index(tiny_dataset):
    from autorig.data.dataset import SampleIndex

    idx = SampleIndex(tiny_dataset, "train")
    assert len(idx) == 3 * len(idx.shards)
    path, k = idx[len(idx) - 1]
    assert k == 2 and path == idx.shards[-1]
    s = idx.sample(1)
    assert s["verts"].ndim == 2 and s["sdf"].ndim == 3 and s["faces"].ndim == 2


def test_overrides_and_bad_config(tmp_path):
    from autorig.data.build import load_config

    cfg = load_config(TINY, ["sdf.resolution=24", "characters.sources.0.count=2", "poses.bvh_roots=[]"])
    assert cfg["sdf"]["resolution"] == 24 and cfg["characters"]["sources"][0]["count"] == 2
    assert cfg["poses"]["bvh_roots"] == []
    with pytest.raises(ValueError):
        load_config(TINY, ["no_equals_sign"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build_dataset.py"), "--config", str(bad),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def _small_cfg():
    from autorig.data.build import load_config

    return load_config(TINY, ["poses.bvh_roots=[]", "poses.per_character=2", "sdf.resolution=24",
                              "mesh.max_vertices=800"])


def _build_rigged(path, char_id: str):
    """One rigged file built as a training character with :func:`_small_cfg` -> (shard, summary)."""
    from autorig.data.build import CharacterTask, _init_worker, build_character

    cfg = _small_cfg()
    _init_worker(cfg)
    task = CharacterTask(index=0, id=char_id, kind="rigged", split="train", stylise=False,
                         path=str(path), licence="CC0-1.0")
    return build_character(task, cfg)


def test_rigged_source_builds_with_placed_toes(shared_data, tmp_path):
    """A rigged FBX without toes and with a two-segment spine (Quaternius rig) builds; the joints
    placed by rule reach the manifest and the shard's ``joint_placed`` mask, and no other."""
    pytest.importorskip("ufbx")
    from autorig.skeleton import JOINT_INDEX

    shard, summary = _build_rigged(shared_data / "characters" / "quaternius_rig" / "Female_Casual.fbx",
                                   "rig_Female_Casual")

    placed = ["Spine1", "LeftToeBase", "RightToeBase"]
    assert summary["meta"]["placed_joints"] == placed
    assert sorted(np.flatnonzero(shard["joint_placed"])) == sorted(JOINT_INDEX[n] for n in placed)
    assert shard["verts"].shape[0] == 2 and shard["rest_verts"].shape[0] <= 800
    np.testing.assert_allclose(shard["weights"].sum(1), 1.0, atol=1e-5)
    assert summary["licence"] == "CC0-1.0" and summary["source"] == "rigged:Female_Casual.fbx"


def test_flat_shaded_game_character_keeps_its_joints_inside_when_decimated_hard(shared_data):
    """A flat-shaded glTF (Ultimate Modular Women Witch, 13,884 vertices for 6,872 faces)
    decimated to 800 vertices on a 24^3 grid: built unwelded, none of its ground-truth joints
    was inside its posed mesh (measured 0.0: the limbs collapsed); welded, 0.525 are (thin
    forearms and toes of an 800-vertex mesh sample outside a coarse grid)."""
    from autorig.data.build import MIN_JOINTS_INSIDE

    shard, summary = _build_rigged(shared_data / "characters" / "quaternius_ultimate_modular_women" / "Witch.gltf",
                                   "rig_Witch")
    assert shard["rest_verts"].shape[0] <= 800
    assert summary["joints_inside"] >= MIN_JOINTS_INSIDE, summary["joints_inside"]


def test_rigged_folder_plan_keeps_copies_in_one_split(shared_data):
    from autorig.data.build import load_config, plan_characters

    cfg = load_config(TINY, ["characters.sources=[{kind: rigged, root: %s, copies: 3}]"
                             % (shared_data / "characters" / "mixamo_named")])
    tasks = plan_characters(cfg)
    assert len(tasks) == 5 * 3
    by_file = {}
    for t in tasks:
        by_file.setdefault(t.path, set()).add(t.split)
        assert "CC0" in (t.licence or "")
    assert all(len(s) == 1 for s in by_file.values())
    assert sum(t.stylise for t in tasks) >= 10  # every extra copy is a stylised variant


def _mixamo_layout_cfg(root, n: int) -> dict:
    """A folder of ``n`` anny bodies in the Mixamo release's layout (obj + joints + weights) and the
    tiny config that builds it as the ``mixamo_layout`` source (real, rigged characters)."""
    from autorig.data.build import load_config
    from autorig.data.characters import AnnySource

    for d in ("objs", "transforms", "weights", "animated"):
        (root / d).mkdir(parents=True)
    src = AnnySource()
    for k in range(n):
        c = src.random_character(np.random.default_rng(k), f"c{k}")
        with open(root / "objs" / f"char{k}.obj", "w") as f:
            f.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in c.rest_verts * 170.0)
            f.writelines(f"f {a} {b} {c_}\n" for a, b, c_ in c.faces + 1)
        (root / "transforms" / f"char{k}.txt").write_text(
            "\n".join(" ".join(f"{x:.6f}" for x in p) for p in c.rest_joints * 170.0))
        np.savetxt(root / "weights" / f"char{k}.txt", c.weights, fmt="%.6f")
    return load_config(TINY, [f"characters.sources=[{{kind: mixamo_layout, root: {root}}}]",
                              "characters.stylised_fraction=0", "poses.bvh_roots=[]", "poses.per_character=2",
                              "sdf.resolution=24", "mesh.max_vertices=800"])


def test_mixamo_layout_source_builds(tmp_path):
    """paper.yaml's source kind on a small synthetic folder in the release's layout."""
    pytest.importorskip("anny")
    from autorig.data.build import build_dataset
    from autorig.data.dataset import load_manifest

    cfg = _mixamo_layout_cfg(tmp_path / "mixamo", 3)
    m = build_dataset(cfg, tmp_path / "ds", workers=1, progress=False)
    assert m["failed"] == {} and m["total"]["characters"] == 3
    assert set(load_manifest(tmp_path / "ds")["sources"]) == {"mixamo_layout"}
    ids = sorted(i for s in m["splits"].values() for i in s["characters"])
    assert ids == ["mixamo_char0", "mixamo_char1", "mixamo_char2"]
