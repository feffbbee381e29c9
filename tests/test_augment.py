"""Game-asset mesh randomisation (autorig.data.augment): every step keeps the LBS ground truth exact."""
from __future__ import annotations

import numpy as np
import pytest

from autorig.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

J = JOINT_INDEX


@pytest.fixture(scope="module")
def body():
    """One anny body, decimated to ~3K vertices (the augmentations' cost grows with V)."""
    pytest.importorskip("anny")
    from autorig.data.build import decimate_character
    from autorig.data.characters import AnnySource

    c = AnnySource().random_character(np.random.default_rng(7), "anny_test")
    v, f, w = decimate_character(c, 3000)
    return c.replace(rest_verts=v, faces=f, weights=w)


def _pose(seed: int):
    from autorig.data.poses import RandomPoseSource

    return np.asarray(RandomPoseSource(seed, 50, mix=((1.0, "natural"),)).sample(seed % 50).local_rot, dtype=np.float64)


def _matrices(char, local_rot):
    """(22, 4, 4) LBS matrices of a pose for the character's bind skeleton."""
    from autorig.geometry.kinematics import lbs_matrices, local_to_global, posed_joints_from_rotations

    G = np.asarray(local_to_global(local_rot, list(PARENTS)))
    pj = np.asarray(posed_joints_from_rotations(G, char.rest_joints, list(PARENTS)))
    return np.asarray(lbs_matrices(G, pj, char.rest_joints))


def _lbs(verts, weights, M):
    from autorig.geometry.kinematics import lbs

    return np.asarray(lbs(verts, weights, M))


def _boundary_edges(faces) -> int:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    return int((cnt == 1).sum())


def _area(verts, faces) -> float:
    t = verts[faces]
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


def _joints_inside(char, resolution: int = 48) -> float:
    """Fraction of the bind joints inside the mesh by the builder's SDF. In the wide bind
    T-pose a voxel is ~2% of the height, so the toe joints of the plain body are already
    outside; tests compare with the body (the posed-sample bar is the builder test's)."""
    from autorig.geometry.voxel import compute_sdf

    sdf = compute_sdf(char.rest_verts, char.faces, resolution=resolution)
    return float((np.asarray(sdf.sample(char.rest_joints)) < 0).mean())


def _check_valid(char):
    V = char.num_vertices
    assert char.weights.shape == (V, NUM_JOINTS)
    np.testing.assert_allclose(char.weights.sum(1), 1.0, atol=1e-9)
    assert (char.weights >= 0).all()
    assert char.faces.min() >= 0 and char.faces.max() < V
    assert np.isfinite(char.rest_verts).all() and np.isfinite(char.rest_joints).all()


def _steps():
    from autorig.data import augment as A

    return {
        "shells": lambda c, r: A.add_shells(c, r, list(A.SHELL_MIX)),
        "sheets": lambda c, r: A.add_sheets(c, r, list(A.SHEET_MIX)),
        "holes": lambda c, r: A.punch_holes(c, r, count=4),
        "lowpoly": lambda c, r: A.lowpoly(c, r, 300, 2000),
        "soup_full": lambda c, r: A.triangle_soup(c, r, "full"),
        "soup_seams": lambda c, r: A.triangle_soup(c, r, "seams"),
        "proportions": lambda c, r: A.game_proportions(c, r),
        "nonuniform_scale": lambda c, r: A.nonuniform_scale(c, r),
    }


@pytest.mark.parametrize("step", list(_steps()))
def test_every_step_gives_valid_weights(body, step):
    out, rec = _steps()[step](body, np.random.default_rng(3))
    _check_valid(out)
    assert isinstance(rec, dict) and rec


@pytest.mark.parametrize("step", ["shells", "sheets", "holes", "lowpoly", "soup_full", "soup_seams"])
def test_geometry_steps_leave_the_joints_alone(body, step):
    out, _ = _steps()[step](body, np.random.default_rng(4))
    np.testing.assert_array_equal(out.rest_joints, body.rest_joints)


@pytest.mark.parametrize("items,tol", [(["eyes"], 1e-3), (["hair_cards"], 0.1), (["hat"], 0.02), (["belt"], 0.02),
                                       (["shoulder_pads"], 0.04)])
def test_shells_are_appended_and_follow_the_body(body, items, tol):
    """New vertices, posed by LBS, land where the nearest body point's weights would put them."""
    from autorig.data.augment import add_shells
    from autorig.geometry.mesh_ops import transfer_weights

    out, rec = add_shells(body, np.random.default_rng(5), items)
    assert rec["shells"] == items
    V0 = body.num_vertices
    assert out.num_vertices > V0
    np.testing.assert_array_equal(out.rest_verts[:V0], body.rest_verts)
    np.testing.assert_array_equal(out.faces[: len(body.faces)], body.faces)
    new = out.rest_verts[V0:]
    w_near = transfer_weights(body.rest_verts, body.faces, body.weights, new)
    for seed in range(3):
        M = _matrices(out, _pose(seed))
        posed = _lbs(new, out.weights[V0:], M)
        ref = _lbs(new, w_near, M)
        # Within tol (body height 1) of the nearest-surface skinning: rigid items take their part's
        # weights, hair cards are smoothed and kept off the arms, so they differ most.
        assert np.abs(posed - ref).max() < tol, items


def test_eyes_are_rigid_on_the_head(body):
    from autorig.data.augment import add_shells

    out, rec = add_shells(body, np.random.default_rng(6), ["eyes"])
    V0 = body.num_vertices
    eyes = out.rest_verts[V0:]
    assert len(eyes) >= 2 * 12
    np.testing.assert_array_equal(out.weights[V0:, J["Head"]], 1.0)
    # Inside the head's box, in front of its centre.
    head = body.rest_verts[body.weights[:, J["Head"]] > 0.8]
    assert (eyes.mean(0) > head.min(0)).all() and (eyes.mean(0) < head.max(0)).all()
    M = _matrices(out, _pose(11))
    posed = _lbs(eyes, out.weights[V0:], M)
    rigid = eyes @ M[J["Head"], :3, :3].T + M[J["Head"], :3, 3]
    np.testing.assert_allclose(posed, rigid, atol=1e-12)


@pytest.mark.parametrize("item", ["cape", "skirt", "long_hair"])
def test_sheets_are_open_single_layers_that_do_not_tear(body, item):
    from autorig.data.augment import add_sheets

    out, rec = add_sheets(body, np.random.default_rng(8), [item])
    assert rec["sheets"] == [item]
    V0, F0 = body.num_vertices, len(body.faces)
    f = out.faces[F0:] - V0
    v = out.rest_verts[V0:]
    assert _boundary_edges(f) > 0  # open borders (a skirt: waist and hem)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert cnt.max() == 2  # a manifold single layer, no doubled faces
    edges = np.unique(e, axis=0)
    rest_len = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    for seed in range(3):
        pv = _lbs(v, out.weights[V0:], _matrices(out, _pose(seed)))
        ratio = np.linalg.norm(pv[edges[:, 0]] - pv[edges[:, 1]], axis=1) / rest_len
        # LBS cloth stretches where the legs part or the head turns; smoothed weights bound it.
        assert 0.25 < ratio.min() and ratio.max() < 3.0, (item, ratio.min(), ratio.max())
    if item == "cape":
        torso = [J[n] for n in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "LeftShoulder", "RightShoulder")]
        share = out.weights[V0:, torso].sum(1)
        C = rec["cape"]["cols"]
        # Hangs from the upper torso; the hem may share the hips' leg weights.
        assert (share[:C] > 0.85).all() and share.mean() > 0.6


def test_holes_open_the_surface(body):
    from autorig.data.augment import punch_holes

    assert _boundary_edges(body.faces) == 0
    out, rec = punch_holes(body, np.random.default_rng(9), count=4)
    n = len(rec["holes"])
    assert n >= 1 and all(h["faces"] >= 1 for h in rec["holes"])
    assert len(out.faces) == len(body.faces) - sum(h["faces"] for h in rec["holes"])
    assert _boundary_edges(out.faces) >= 3 * n
    # The robust solid fill closes the holes: no joint falls outside for them.
    assert _joints_inside(out) >= _joints_inside(body)


def test_holes_only_where_the_part_is_thick(body):
    """Thin parts (wrists, ankles) cannot hold a hole at the SDF's resolution: the thickness gate."""
    from autorig.data.augment import _thickness, hole_min_thickness, punch_holes

    _, rec = punch_holes(body, np.random.default_rng(9), count=3, min_thickness=0.0)
    assert len(rec["holes"]) == 3
    _, rec = punch_holes(body, np.random.default_rng(9), count=3, min_thickness=1.0)
    assert rec["holes"] == []
    # The gate measures the part, not the ray's length: a hand is far thinner than the hips.
    w = body.weights[body.faces].mean(1)
    hand = np.flatnonzero(w[:, J["LeftHand"]] > 0.9)[:20]
    hips = np.flatnonzero(w[:, J["Hips"]] > 0.9)[:20]
    th_hand = _thickness(body.rest_verts, body.faces, hand)
    th_hips = _thickness(body.rest_verts, body.faces, hips)
    assert np.median(th_hand) < hole_min_thickness(64) < np.median(th_hips)


def test_lowpoly_hits_the_requested_range(body):
    from autorig.data.augment import lowpoly

    counts = []
    for seed in range(6):
        out, rec = lowpoly(body, np.random.default_rng(seed), 300, 2500)
        assert 300 <= rec["lowpoly"] <= 2500
        assert out.num_vertices == rec["vertices"] <= rec["lowpoly"]
        assert out.num_vertices >= 0.8 * rec["lowpoly"]
        counts.append(out.num_vertices)
    assert len(set(counts)) > 1
    # cap (the builder's mesh.max_vertices) bounds the range
    out, rec = lowpoly(body, np.random.default_rng(0), 300, 8000, cap=500)
    assert out.num_vertices <= 500


@pytest.mark.parametrize("mode", ["full", "seams"])
def test_soup_duplicates_vertices_on_the_same_surface(body, mode):
    from autorig.data.augment import triangle_soup

    out, rec = triangle_soup(body, np.random.default_rng(10), mode)
    assert out.num_vertices > body.num_vertices and len(out.faces) == len(body.faces)
    if mode == "full":
        assert out.num_vertices == 3 * len(body.faces)
    # Same triangles (positions and weights per corner), so the same area and the same posed surface.
    np.testing.assert_array_equal(out.rest_verts[out.faces], body.rest_verts[body.faces])
    np.testing.assert_array_equal(out.weights[out.faces], body.weights[body.faces])
    assert _area(out.rest_verts, out.faces) == pytest.approx(_area(body.rest_verts, body.faces), rel=1e-12)
    assert len(np.unique(out.rest_verts, axis=0)) == len(np.unique(body.rest_verts, axis=0))
    assert _boundary_edges(out.faces) > 0


@pytest.mark.parametrize("style", ["big_head", "big_hands_feet", "chibi", "long_arms", "short_legs"])
def test_proportions_move_joints_and_mesh_together(body, style):
    from autorig.data.augment import game_proportions

    out, rec = game_proportions(body, np.random.default_rng(12), style)
    assert rec["proportions"] == style
    assert np.abs(out.rest_joints - body.rest_joints).max() > 0.01
    assert out.rest_verts[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    assert np.ptp(out.rest_verts[:, 1]) == pytest.approx(1.0)
    # In the T-pose the thin wrists and toes flip sides with the voxel alignment; the mesh
    # leaving its skeleton would lose many more.
    assert _joints_inside(out) >= _joints_inside(body) - 2.5 / NUM_JOINTS
    if style == "big_head":
        def head_size(c):
            return np.ptp(c.rest_verts[c.weights[:, J["Head"]] > 0.8], axis=0).max()
        assert head_size(out) > 1.2 * head_size(body)
    if style == "big_hands_feet":
        def part(c, n):
            return np.ptp(c.rest_verts[c.weights[:, J[n]] > 0.8], axis=0).max() / np.ptp(c.rest_verts[:, 1])
        assert part(out, "LeftHand") > 1.2 * part(body, "LeftHand")


def test_nonuniform_scale_is_exact(body):
    from autorig.data.augment import nonuniform_scale

    out, rec = nonuniform_scale(body, np.random.default_rng(13), 0.85, 1.15)
    s = np.array([rec["scale_xz"][0], 1.0, rec["scale_xz"][1]])
    assert ((s >= 0.85) & (s <= 1.15)).all() and s[[0, 2]].tolist() != [1.0, 1.0]
    np.testing.assert_allclose(out.rest_verts, body.rest_verts * s, rtol=0, atol=1e-4)
    np.testing.assert_allclose(out.rest_joints, body.rest_joints * s, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(out.weights, body.weights)


def test_augment_character_is_deterministic_and_gated(body):
    from autorig.data.augment import augment_character

    params = {"prob": 1.0, "shells": 1.0, "sheets": 1.0, "holes": 1.0, "lowpoly": 1.0, "soup": 1.0,
              "proportions": 1.0, "nonuniform_scale": 1.0}
    a, ra = augment_character(body, np.random.default_rng(21), params, max_vertices=1500)
    b, rb = augment_character(body, np.random.default_rng(21), params, max_vertices=1500)
    assert ra == rb and ra["applied"] == ["proportions", "nonuniform_scale", "shells", "sheets", "lowpoly",
                                          "holes", "soup"]
    for k in ("rest_verts", "faces", "weights", "rest_joints"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert a.meta["augment"] == ra
    assert a.num_vertices <= 1500  # the builder will not decimate the soup away
    _check_valid(a)
    c, rc = augment_character(body, np.random.default_rng(22), params, max_vertices=1500)
    assert rc != ra
    # prob 0: the character comes back untouched
    d, rd = augment_character(body, np.random.default_rng(21), {"prob": 0.0})
    assert rd == {"applied": []} and d is body


def test_builder_with_augment_keeps_ground_truth(tmp_path):
    """A small anny build, every character augmented: LBS ground truth, joints inside the SDF
    (the builder's bar), the recipe in the summary's meta."""
    pytest.importorskip("anny")
    from autorig.data.build import build_dataset, load_config
    from autorig.data.dataset import SPLITS, list_shards, load_shard
    from autorig.geometry.kinematics import lbs, lbs_matrices
    from autorig.geometry.voxel import GridSpec, SDFGrid

    overrides = ["characters.sources=[{kind: anny, count: 6}]", "characters.stylised_fraction=0.0",
                 "poses.per_character=2", "poses.mocap_fraction=0.0", "poses.random_count=100",
                 "mesh.max_vertices=1500", "sdf.resolution=64",
                 "augment={prob: 1.0}"]  # every character augmented, each step at its default rate
    cfg = load_config(None, overrides)
    m = build_dataset(cfg, tmp_path / "aug", workers=1, progress=False)
    assert m["failed"] == {} and m["total"]["characters"] == 6
    applied = []
    inside = total = 0
    for split in SPLITS:
        for path in list_shards(tmp_path / "aug", split):
            d = load_shard(path)
            summary = (tmp_path / "aug" / ".summaries" / f"{path.stem}.json").read_text()
            import json

            rec = json.loads(summary)["meta"]["augment"]
            applied += rec["applied"]
            assert d["rest_verts"].shape[0] <= 1500
            b = d["rest_joints"].astype(np.float64)
            for p in range(d["verts"].shape[0]):
                s, o = float(d["norm_scale"][p]), d["norm_offset"][p].astype(np.float64)
                joints = d["joints"][p] / s + o
                v = np.asarray(lbs(d["rest_verts"].astype(np.float64), d["weights"].astype(np.float64),
                                   lbs_matrices(d["rotations"][p].astype(np.float64), joints, b)))
                np.testing.assert_allclose(v, d["verts"][p] / s + o, atol=2e-4)
                R = d["sdf"].shape[-1]
                grid = SDFGrid(values=d["sdf"][p].astype(np.float32),
                               spec=GridSpec(origin=d["grid_origin"][p], voxel_size=float(d["voxel_size"][p]),
                                             resolution=R))
                vals = np.asarray(grid.sample(d["joints"][p].astype(np.float64)))
                inside += int((vals < 0).sum())
                total += vals.size
    assert len(set(applied)) >= 4
    assert total == 6 * 2 * NUM_JOINTS
    # Without augmentation these poses keep 255/264; the misses are the plain bodies' (toes, knees
    # of kneeling poses) plus a 568-vertex body's forearm and hand, about a voxel thick at R = 64.
    assert inside / total >= 0.95, f"{inside}/{total} joints inside"


def test_builder_without_augmentation_is_unchanged(tmp_path):
    """An ``augment:`` section that augments nothing gives the bytes of a config without one:
    the hook draws from its own generator, never from the character's or the poses'."""
    pytest.importorskip("anny")
    from autorig.data.build import build_dataset, load_config

    base = ["characters.sources=[{kind: anny, count: 2}]", "characters.stylised_fraction=0.5",
            "poses.per_character=1", "poses.mocap_fraction=0.0", "poses.random_count=50",
            "mesh.max_vertices=800", "sdf.resolution=32"]
    a = build_dataset(load_config(None, base), tmp_path / "a", workers=1, progress=False)
    b = build_dataset(load_config(None, base + ["augment={prob: 0.0}"]), tmp_path / "b", workers=1, progress=False)
    assert a["total"]["characters"] == 2 and a["content_hash"] == b["content_hash"]


# --------------------------------------------------------------------------- JointNet / FacingNet grid shapes

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _ball_sdf(R: int, centre, radius: float) -> np.ndarray:
    i = np.indices((R, R, R), dtype=np.float64).transpose(1, 2, 3, 0)
    return (np.linalg.norm(i - np.asarray(centre), axis=-1) - radius).astype(np.float32)


@settings(max_examples=15, deadline=None)
@given(s=st.floats(0.8, 1.25), off=st.floats(-1.5, 1.5),
       cx=st.floats(-4, 4), cy=st.floats(-4, 4), cz=st.floats(-4, 4))
def test_shape_jitter_equal_scales_is_an_exact_distance_field(s, off, cx, cy, cz):
    """Equal scales about the centre and an offset: a ball of radius r at p becomes the ball of
    radius s r + off at c + s (p - c), its centre carried as a joint."""
    from autorig.train.datasets import shape_jitter

    R = 48   # large enough that no voxel near the surface reads from beyond the grid's edge
    c = (R - 1) / 2.0
    p = np.array([c + cx, c + cy, c + cz])
    sdf = _ball_sdf(R, p, 9.0)
    out, j = shape_jitter(sdf, p[None], [s, s, s], off)
    q = c + (p - c) * s
    np.testing.assert_allclose(j[0], q, atol=1e-9)
    want = _ball_sdf(R, q, 9.0 * s + off)
    near = np.abs(want) < 4.0   # near the surface; trilinear reads of a curved field err by < 0.1 voxel
    assert np.abs(out - want)[near].max() < 0.1


def test_shape_jitter_stretches_each_axis_by_its_own_factor():
    """Per-axis scales: the body's extent along each axis scales by that axis' factor, and a joint
    inside stays inside (the joints move with the shape)."""
    from autorig.train.datasets import shape_jitter

    R = 48
    c = (R - 1) / 2.0
    i = np.indices((R, R, R), dtype=np.float64).transpose(1, 2, 3, 0)
    half = np.array([6.0, 14.0, 4.0])            # a box: thin in z, tall in y
    q = np.abs(i - c) - half
    sdf = (np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)).astype(np.float32)
    scales = np.array([1.2, 0.85, 1.1])
    joints = np.array([[c + 5.0, c - 13.0, c + 3.5]])   # near a corner, inside
    out, j = shape_jitter(sdf, joints, scales, 0.0)
    inside = out < 0
    for ax in range(3):
        other = tuple(a for a in range(3) if a != ax)
        idx = np.nonzero(inside.any(axis=other))[0]
        extent = idx.max() - idx.min() + 1
        assert abs(extent - 2 * half[ax] * scales[ax]) <= 2.0
    k = np.round(j[0]).astype(int)
    assert out[tuple(k)] < 0
