"""Voxel grid conventions and the signed distance field."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from autorig.geometry.voxel import GridSpec, SDFGrid, closest_points_on_triangles, compute_sdf

R_SPHERE = 0.4


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=5, radius=R_SPHERE)


# ------------------------------------------------------------------ GridSpec


def test_voxel_centre_convention():
    spec = GridSpec(origin=[1.0, -2.0, 0.5], voxel_size=0.25, resolution=8)
    np.testing.assert_allclose(spec.grid_to_world([0, 0, 0]), [1.125, -1.875, 0.625])
    np.testing.assert_allclose(spec.grid_to_world([7, 7, 7]), [1 + 7.5 * 0.25, -2 + 7.5 * 0.25, 0.5 + 7.5 * 0.25])
    # the grid corner is index -0.5, the far corner R - 0.5
    np.testing.assert_allclose(spec.world_to_grid(spec.origin), [-0.5] * 3)
    np.testing.assert_allclose(spec.world_to_grid(spec.origin + 8 * 0.25), [7.5] * 3)
    c = spec.centres()
    assert c.shape == (8, 8, 8, 3)
    # array order [i, j, k] = [x, y, z]
    np.testing.assert_allclose(c[3, 5, 6], spec.grid_to_world([3, 5, 6]))
    np.testing.assert_allclose(spec.axis_centres()[1], c[0, :, 0, 1])


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31), st.integers(4, 100))
def test_grid_world_round_trip(seed, resolution):
    rng = np.random.default_rng(seed)
    spec = GridSpec(rng.normal(size=3), rng.uniform(0.01, 2), resolution)
    idx = rng.uniform(-1, resolution, size=(20, 3))
    np.testing.assert_allclose(spec.world_to_grid(spec.grid_to_world(idx)), idx, atol=1e-9)
    p = rng.normal(size=(20, 3))
    np.testing.assert_allclose(spec.grid_to_world(spec.world_to_grid(p)), p, atol=1e-9)
    back = GridSpec.from_dict(spec.to_dict())
    np.testing.assert_array_equal(back.origin, spec.origin)
    assert (back.voxel_size, back.resolution) == (spec.voxel_size, spec.resolution)


def test_gridspec_fit_centres_the_mesh_with_margin():
    verts = np.array([[0, 0, 0], [2, 1, 0.5]], dtype=float)
    spec = GridSpec.fit(verts, resolution=64, margin=0.1)
    side = spec.voxel_size * 64
    np.testing.assert_allclose(side, 2 / 0.8)
    np.testing.assert_allclose(spec.origin + side / 2, [1, 0.5, 0.25])
    g = spec.world_to_grid(verts)
    # the largest extent spans the central 80% of the cube
    np.testing.assert_allclose(g[:, 0], [0.1 * 64 - 0.5, 0.9 * 64 - 0.5])


# ------------------------------------------------------------------ exact point-triangle distance


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31))
def test_closest_points_on_triangles_is_optimal(seed):
    rng = np.random.default_rng(seed)
    a, b, c = rng.normal(size=(3, 200, 3))
    p = rng.normal(size=(200, 3)) * 2
    q = closest_points_on_triangles(a, b, c, p)
    d = np.linalg.norm(q - p, axis=1)
    # compare with a dense barycentric sampling of each triangle (never closer than exact)
    u, v = np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 60))
    keep = u + v <= 1
    u, v = u[keep], v[keep]
    samples = a[:, None] + (b - a)[:, None] * u[None, :, None] + (c - a)[:, None] * v[None, :, None]
    ds = np.linalg.norm(samples - p[:, None], axis=-1).min(1)
    assert np.all(d <= ds + 1e-12)
    assert np.all(ds - d < 0.05 * np.linalg.norm(b - a, axis=1).max())
    # the closest point lies on the triangle's plane
    n = np.cross(b - a, c - a)
    np.testing.assert_allclose(np.einsum("ij,ij->i", q - a, n), 0, atol=1e-9)


def test_closest_points_degenerate_triangle():
    a = np.array([[0.0, 0, 0]])
    b = np.array([[1.0, 0, 0]])
    p = np.array([[0.5, 1, 0]])
    np.testing.assert_allclose(closest_points_on_triangles(a, b, b.copy(), p), [[0.5, 0, 0]])
    np.testing.assert_allclose(closest_points_on_triangles(a, a.copy(), a.copy(), p), [[0, 0, 0]])


# ------------------------------------------------------------------ SDF


@pytest.mark.parametrize("resolution", [64, 88])
def test_sphere_sdf_matches_analytic(sphere, resolution):
    sdf = compute_sdf(sphere.vertices, sphere.faces, resolution=resolution)
    assert sdf.values.shape == (resolution,) * 3 and sdf.values.dtype == np.float32
    analytic = np.linalg.norm(sdf.spec.centres(), axis=-1) - R_SPHERE
    err = np.abs(sdf.values - analytic) / sdf.voxel_size
    assert err.max() < 1.0
    assert err.mean() < 0.1
    # within the exact band (0.75 voxel) distances are exact up to the tessellation;
    # a few voxels there and just beyond take the best of several closest points
    near = np.abs(analytic) < 0.75 * sdf.voxel_size
    assert np.median(err[near]) < 0.01
    assert err[near].max() < 0.15
    assert err[np.abs(analytic) < 3 * sdf.voxel_size].mean() < 0.05
    # the sign is right everywhere except on the surface itself
    clear = np.abs(analytic) > 0.02 * sdf.voxel_size
    assert np.all((sdf.values[clear] < 0) == (analytic[clear] < 0))


def test_sdf_independent_of_face_orientation(sphere):
    rng = np.random.default_rng(0)
    faces = sphere.faces.copy()
    flip = rng.random(len(faces)) < 0.5
    faces[flip] = faces[flip][:, ::-1]
    a = compute_sdf(sphere.vertices, sphere.faces, 48)
    b = compute_sdf(sphere.vertices, faces, 48)
    np.testing.assert_allclose(a.values, b.values, atol=1e-6)


def test_sdf_mesh_with_hole_is_filled(sphere):
    spec = GridSpec.fit(sphere.vertices, 64)
    h = spec.voxel_size
    # remove a cap of ~3 voxels across at the top
    centres = sphere.triangles_center
    keep = ~((centres[:, 1] > 0) & (np.hypot(centres[:, 0], centres[:, 2]) < 1.5 * h))
    assert (~keep).sum() > 10
    holed = sphere.faces[keep]
    assert not trimesh.Trimesh(sphere.vertices, holed).is_watertight
    sdf = compute_sdf(sphere.vertices, holed, spec=spec)
    analytic = np.linalg.norm(spec.centres(), axis=-1) - R_SPHERE
    inside = sdf.values < 0
    expected = analytic < 0
    # the interior is solid; disagreement is confined to the lid of the hole
    assert inside[32, 32, 32]
    assert (inside != expected).sum() < 0.002 * expected.sum()
    wrong = np.argwhere(inside != expected)
    if len(wrong):
        p = spec.grid_to_world(wrong)
        assert np.all(p[:, 1] > R_SPHERE - 3 * h)


def test_sdf_two_shells_and_self_intersection():
    a = trimesh.creation.icosphere(4, radius=0.25)
    b = trimesh.creation.icosphere(4, radius=0.25)
    b.apply_translation([0.3, 0, 0])  # overlaps a: their surfaces intersect
    c = trimesh.creation.icosphere(4, radius=0.15)
    c.apply_translation([-0.55, 0, 0])  # a separate shell
    mesh = trimesh.util.concatenate([a, b, c])
    sdf = compute_sdf(mesh.vertices, mesh.faces, 64)
    spec = sdf.spec
    p = spec.centres().reshape(-1, 3)
    d_a = np.linalg.norm(p, axis=1) - 0.25
    d_b = np.linalg.norm(p - [0.3, 0, 0], axis=1) - 0.25
    d_c = np.linalg.norm(p - [-0.55, 0, 0], axis=1) - 0.15
    union_inside = np.minimum(np.minimum(d_a, d_b), d_c) < 0
    got = sdf.values.reshape(-1)
    # Signs may slip within about a voxel of the seam where the two surfaces cross.
    h = spec.voxel_size
    wrong = (got < 0) != union_inside
    near_seam = (np.abs(d_a) < 1.5 * h) & (np.abs(d_b) < 1.5 * h)
    # (centres on the faceted surface have no meaningful sign)
    on_surface = np.abs(np.minimum(np.minimum(d_a, d_b), d_c)) < 0.05 * h
    assert not np.any(wrong & ~near_seam & ~on_surface)
    assert (wrong & ~on_surface).sum() < 0.2 * near_seam.sum()
    # True SDF of the solid: the buried parts of the spheres' surfaces leave no trace.
    # Reference: distance to dense samples of the union's boundary.
    s = np.concatenate([trimesh.sample.sample_surface(m, 60000, seed=1)[0] for m in (a, b, c)])
    # (samples lie on the flat facets, up to ~2e-4 inside the analytic spheres)
    on_boundary = (np.linalg.norm(s, axis=1) > 0.25 - 1e-3) & (np.linalg.norm(s - [0.3, 0, 0], axis=1) > 0.25 - 1e-3)
    tree = cKDTree(s[on_boundary])
    buried = (np.abs(d_a) < spec.voxel_size) & (d_b < -3 * spec.voxel_size)  # a's surface inside b
    assert buried.sum() > 20
    ref = -tree.query(p[buried])[0]
    # the buried surface (within a voxel of these centres) does not dent the field
    assert np.all(got[buried] < -1.5 * spec.voxel_size)
    # errors stay below a voxel and a bit, the largest near the seam where the surfaces cross
    np.testing.assert_array_less(np.abs(got[buried] - ref), 1.2 * spec.voxel_size)
    pick = np.random.default_rng(0).choice(len(p), 5000, replace=False)
    ref = tree.query(p[pick])[0]
    ref = np.where(union_inside[pick], -ref, ref)
    err = np.abs(got[pick] - ref)
    assert err[~near_seam[pick]].max() < 1.2 * h
    assert err.max() < 2.0 * h  # a sign slip at the seam
    assert err.mean() < 0.2 * h


def test_sdf_narrow_gap_stays_outside():
    # Two slabs joined at the top, a gap of ~3 voxels between them (like legs): the
    # hole-closing must not fill the gap, which is open on three sides.
    left = trimesh.creation.box(extents=[0.2, 0.8, 0.4])
    left.apply_translation([-0.1 - 0.025, 0, 0])
    right = left.copy()
    right.apply_translation([0.25, 0, 0])
    top = trimesh.creation.box(extents=[0.45, 0.15, 0.4])
    top.apply_translation([0, 0.45, 0])
    mesh = trimesh.util.concatenate([left, right, top])
    sdf = compute_sdf(mesh.vertices, mesh.faces, 64)
    h = sdf.voxel_size
    assert 2.5 < 0.05 / h < 2 * 2.0  # resolvable, yet narrower than the hole-closing diameter
    ys = np.linspace(-0.35, 0.3, 30)
    gap = np.stack([np.zeros_like(ys), ys, np.zeros_like(ys)], 1)
    assert np.all(sdf.sample(gap) > 0)
    solid = np.stack([np.full_like(ys, -0.125), ys, np.zeros_like(ys)], 1)
    assert np.all(sdf.sample(solid) < -0.05)


@pytest.mark.parametrize("welded", [False, True])
@pytest.mark.parametrize("radius_voxels", [0.6, 1.0, 1.6])
def test_sdf_thin_limb_keeps_its_interior(radius_voxels, welded):
    # A limb thinner than the voxel size encloses no free voxel; its inside must still
    # be negative (the wrists and toes of a body at 40^3 or 64^3 are like this), both
    # as a separate shell and as part of the body's connected mesh.
    body = trimesh.creation.icosphere(4, radius=0.3)
    spec = GridSpec.fit(np.array([[-0.3, -0.3, -0.3], [0.75, 0.3, 0.3]]), 64)
    h = spec.voxel_size
    r = radius_voxels * h
    arm = trimesh.creation.capsule(height=0.45, radius=r, count=[24, 24])
    arm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # along x
    arm.apply_translation([0.25 + 0.225, 0.004, -0.003])  # off the voxel-centre lattice
    mesh = trimesh.util.concatenate([body, arm])
    faces = mesh.faces.copy()
    if welded:  # share a vertex of the buried end of the arm with the body
        arm_ids = np.arange(len(body.vertices), len(mesh.vertices))
        k = arm_ids[np.argmin(mesh.vertices[arm_ids, 0])]
        faces[faces == k] = np.argmin(np.linalg.norm(body.vertices - mesh.vertices[k], axis=1))
    sdf = compute_sdf(mesh.vertices, faces, spec=spec)
    # every voxel centre inside the limb is negative, with its true depth
    c = spec.centres()
    radial = np.hypot(c[..., 1] - 0.004, c[..., 2] + 0.003)
    limb = (c[..., 0] > 0.32) & (c[..., 0] < 0.65) & (radial < r - 0.05 * h)
    assert limb.sum() >= 10
    assert np.all(sdf.values[limb] < 0)
    np.testing.assert_allclose(sdf.values[limb], radial[limb] - r, atol=0.05 * h)
    if radius_voxels >= 1.0:  # thick enough for the interpolated axis to be inside too
        axis = np.stack([np.linspace(0.32, 0.65, 40), np.full(40, 0.004), np.full(40, -0.003)], 1)
        assert np.all(sdf.sample(axis) < 0)
    # just beside the limb it is outside
    beside = (c[..., 0] > 0.32) & (c[..., 0] < 0.65) & (radial > r + 0.05 * h) & (radial < r + 2 * h)
    assert np.all(sdf.values[beside] > 0)


def test_sdf_open_sheet_has_no_interior():
    plane = trimesh.creation.box(extents=[0.8, 0.8, 0.8])
    # one face of a box only: an open, flat sheet
    top = plane.faces[plane.triangles_center[:, 2] > 0.39]
    sdf = compute_sdf(plane.vertices, top, 32)
    assert (sdf.values < -1e-6).sum() == 0
    assert sdf.values.min() > -1e-6


def test_sample_is_trilinear():
    spec = GridSpec([0, 0, 0], 0.1, 10)
    c = spec.centres()
    values = (2 * c[..., 0] - c[..., 1] + 0.5 * c[..., 2]).astype(np.float32)
    grid = SDFGrid(values, spec)
    rng = np.random.default_rng(0)
    p = rng.uniform(0.05, 0.95, size=(100, 3))  # inside the span of the centres
    np.testing.assert_allclose(grid.sample(p), 2 * p[:, 0] - p[:, 1] + 0.5 * p[:, 2], atol=1e-5)
    np.testing.assert_allclose(grid.sample(c[2, 3, 4]), values[2, 3, 4], atol=1e-6)
    assert grid.sample(p.reshape(10, 10, 3)).shape == (10, 10)


# ------------------------------------------------------------------ real characters (../shared)

SHARED = __import__("pathlib").Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.mark.shared
def test_sdf_volume_of_real_characters():
    # The Mixamo characters in ../shared are single watertight shells: the SDF's
    # interior must hold the mesh's exact volume, within what a 64^3 grid resolves on
    # limbs a few voxels thick (measured: 0.94-1.02).
    from autorig.geometry.normalize import fit_normalization
    from autorig.io.mesh import load_mesh

    files = sorted(SHARED.glob("characters/mixamo_named/*.fbx"))
    if not files:
        pytest.skip("../shared/data is absent")
    checked = 0
    for path in files:
        mesh = load_mesh(path)
        up = mesh.up_axis if mesh.up_axis in ("X", "Y", "Z", "-X", "-Y", "-Z") else "Y"
        v = fit_normalization(mesh.verts, up).apply(mesh.verts)
        tm = trimesh.Trimesh(v, mesh.faces)
        if not tm.is_watertight or len(tm.split(only_watertight=False)) != 1:
            continue
        sdf = compute_sdf(v, mesh.faces, 64)
        voxel_volume = (sdf.values < 0).sum() * sdf.voxel_size**3
        assert abs(voxel_volume / abs(tm.volume) - 1) < 0.1, path.name
        checked += 1
    assert checked >= 3


@pytest.mark.shared
def test_bind_joints_of_real_characters_are_inside():
    # The 22 bind joints of the characters in ../shared sample negative in their
    # 64^3 SDF (measured: 108/110 for the Mixamo characters, 225/240 for Quaternius'
    # multi-shell, partly open ones; the rest are toes, hips and hands at the surface
    # of sub-voxel parts, and the Cowboy's knees, which lie outside its mesh). For
    # single-shell watertight meshes the sign agrees with exact containment wherever
    # the joint is more than half a voxel from the surface.
    from autorig.geometry.normalize import fit_normalization
    from autorig.io.character import load_rigged

    # The two folders these figures were measured on; every shared character's joints are
    # checked against the exact surface distance in tests/test_shared_characters.py.
    files = sorted(SHARED.glob("characters/mixamo_named/*.fbx")) + sorted(SHARED.glob("characters/quaternius_rig/*.fbx"))
    if not files:
        pytest.skip("../shared/data is absent")
    inside = total = compared = 0
    for path in files:
        c = load_rigged(path, anim=False).to_22()
        n = fit_normalization(c.rest_verts, c.up_axis)
        verts = n.apply(c.rest_verts)
        joints = n.apply(c.rest_joints)
        joints = joints[np.isfinite(joints).all(1)]  # rigs without toes report them missing
        sdf = compute_sdf(verts, c.faces, 64)
        vals = sdf.sample(joints)
        inside += int((vals < 0).sum())
        total += len(joints)
        mesh = trimesh.Trimesh(verts, c.faces, process=False)
        # (ray-parity containment is only right for one shell: overlapping shells break it)
        if mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1:
            _, dist, _ = trimesh.proximity.closest_point(mesh, joints)
            clear = dist > 0.5 * sdf.voxel_size
            np.testing.assert_array_equal(vals[clear] < 0, mesh.contains(joints[clear]), err_msg=path.name)
            compared += int(clear.sum())
    assert inside / total >= 0.93, f"{inside}/{total}"
    assert compared >= 80
