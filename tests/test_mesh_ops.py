"""Mesh utilities: edges, decimation, weight transfer, kNN graph."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.geometry.mesh_ops import (
    closest_surface_points,
    decimate,
    knn_graph,
    mesh_edges,
    remove_unreferenced,
    transfer_weights,
    weld,
)

SETTINGS = settings(max_examples=30, deadline=None)


def grid_plane(n=20, size=1.0):
    """A flat (n x n)-vertex square in z = 0, triangulated."""
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n), indexing="ij")
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return verts, faces


# ------------------------------------------------------------------ edges


def test_mesh_edges_closed_meshes_satisfy_euler():
    for mesh in (trimesh.creation.box(), trimesh.creation.icosphere(3), trimesh.creation.capsule()):
        e = mesh_edges(mesh.faces)
        assert np.all(e[:, 0] < e[:, 1])
        assert len(np.unique(e, axis=0)) == len(e)
        # genus 0: V - E + F = 2; and each edge of a closed manifold has two faces: 3F = 2E
        assert len(mesh.vertices) - len(e) + len(mesh.faces) == 2
        assert 3 * len(mesh.faces) == 2 * len(e)


@SETTINGS
@given(st.integers(0, 2**31))
def test_mesh_edges_cover_every_face_side(seed):
    rng = np.random.default_rng(seed)
    faces = rng.integers(0, 30, size=(40, 3))
    e = {tuple(r) for r in mesh_edges(faces)}
    for f in faces:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            if a != b:
                assert (min(a, b), max(a, b)) in e
    assert all(a < b for a, b in e)
    used = {(min(a, b), max(a, b)) for f in faces for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])) if a != b}
    assert e == used


# ------------------------------------------------------------------ decimate


@pytest.mark.parametrize("target", [500, 2000, 8000])
def test_decimate_respects_bound_and_shape(target):
    sphere = trimesh.creation.icosphere(subdivisions=6)  # 40962 vertices
    capsule = trimesh.creation.capsule(height=1.0, radius=0.2, count=[48, 48])
    capsule.apply_translation([1.5, 0, 0])
    mesh = trimesh.util.concatenate([sphere, capsule])  # two shells
    v, f = decimate(mesh.vertices, mesh.faces, target)
    assert len(v) <= target
    assert len(v) >= 0.8 * target  # it should not overshoot either
    assert f.min() >= 0 and f.max() < len(v)
    assert len(np.unique(f.reshape(-1))) == len(v)  # no unreferenced vertices
    # the decimated surface stays on the original one: distance is a small fraction of the size
    _, dist, _ = trimesh.proximity.closest_point(mesh, v[:: max(1, len(v) // 500)])
    assert dist.max() < 0.03


def test_decimate_small_mesh_unchanged():
    box = trimesh.creation.box()
    v, f = decimate(box.vertices, box.faces, 100)
    np.testing.assert_array_equal(v, box.vertices)
    np.testing.assert_array_equal(f, box.faces)


def test_decimate_open_mesh():
    verts, faces = grid_plane(80)
    v, f = decimate(verts, faces, 1000)
    assert len(v) <= 1000
    np.testing.assert_allclose(v[:, 2], 0, atol=1e-9)


def _flat_shaded(mesh):
    """Every face with its own three vertices (a flat-shaded game export)."""
    return mesh.vertices[mesh.faces.reshape(-1)], np.arange(3 * len(mesh.faces)).reshape(-1, 3)


def test_weld_inverts_a_flat_shaded_split():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    sv, sf = _flat_shaded(sphere)
    v, f, index = weld(sv, sf)
    assert len(v) == len(sphere.vertices) and len(f) == len(sf)
    np.testing.assert_array_equal(v[index], sv)
    np.testing.assert_array_equal(v[f], sv[sf])        # the same triangles, now sharing corners
    assert len(mesh_edges(f)) == len(mesh_edges(sphere.faces))


@pytest.mark.parametrize("target", [3000, 800])
def test_decimate_keeps_the_shape_of_a_flat_shaded_body(target):
    # A body of a thick torso and a thin leg, flat-shaded: to the quadric collapse every
    # unwelded edge is a border, and the thin part used to vanish (a game character's feet
    # ended 0.18 of its height from any vertex).
    torso = trimesh.creation.capsule(height=0.6, radius=0.25, count=[40, 40])
    leg = trimesh.creation.cylinder(radius=0.04, height=0.8, sections=24)
    leg.apply_translation([0.1, 0, -0.7])
    body = trimesh.util.concatenate([torso, leg])
    sv, sf = _flat_shaded(body)
    assert len(sv) > 3 * target
    v, f = decimate(sv, sf, target)
    assert len(v) <= target
    # every part of the original surface keeps a vertex nearby, the foot end included
    from scipy.spatial import cKDTree

    d, _ = cKDTree(v).query(body.vertices)
    assert d.max() < 0.08
    foot = body.vertices[body.vertices[:, 2] < -1.05]
    assert len(foot) and cKDTree(v).query(foot)[0].max() < 0.03
    if len(np.unique(body.vertices, axis=0)) <= target:   # the welded copy fits: no collapse at all
        assert len(v) == len(np.unique(body.vertices, axis=0))


def test_remove_unreferenced():
    v = np.arange(15.0).reshape(5, 3)
    f = np.array([[0, 2, 4]])
    v2, f2 = remove_unreferenced(v, f)
    np.testing.assert_array_equal(v2, v[[0, 2, 4]])
    np.testing.assert_array_equal(f2, [[0, 1, 2]])


# ------------------------------------------------------------------ transfer_weights


def test_transfer_weights_reproduces_linear_field_on_plane():
    # Weights affine in (x, y) are reproduced exactly by barycentric interpolation,
    # at the projection of each query point onto the surface.
    verts, faces = grid_plane(15)
    x, y = verts[:, 0], verts[:, 1]
    w = np.stack([0.2 + 0.3 * x, 0.3 + 0.2 * y, 0.5 - 0.3 * x - 0.2 * y], 1)
    rng = np.random.default_rng(0)
    q = np.concatenate([rng.uniform(0, 1, (300, 2)), rng.uniform(-0.2, 0.2, (300, 1))], 1)
    out = transfer_weights(verts, faces, w, q)
    qx, qy = q[:, 0], q[:, 1]
    expected = np.stack([0.2 + 0.3 * qx, 0.3 + 0.2 * qy, 0.5 - 0.3 * qx - 0.2 * qy], 1)
    np.testing.assert_allclose(out, expected, atol=1e-9)


def test_transfer_weights_at_source_vertices_and_decimated_mesh():
    sphere = trimesh.creation.icosphere(4)
    rng = np.random.default_rng(1)
    w = rng.random((len(sphere.vertices), 22)) ** 4
    w /= w.sum(1, keepdims=True)
    np.testing.assert_allclose(transfer_weights(sphere.vertices, sphere.faces, w, sphere.vertices), w, atol=1e-9)
    v, f = decimate(sphere.vertices, sphere.faces, 600)
    out = transfer_weights(sphere.vertices, sphere.faces, w, v)
    assert out.shape == (len(v), 22)
    np.testing.assert_allclose(out.sum(1), 1.0, atol=1e-9)
    assert out.min() >= 0


@SETTINGS
@given(st.integers(0, 2**31))
def test_closest_surface_points_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.icosphere(1)
    verts = mesh.vertices * rng.uniform(0.5, 2.0, size=3) + 0.05 * rng.normal(size=mesh.vertices.shape)
    q = rng.normal(size=(40, 3)) * 1.5
    close, tri = closest_surface_points(verts, mesh.faces, q)
    tris = verts[mesh.faces]
    allc = trimesh.triangles.closest_point(np.repeat(tris[None], len(q), 0).reshape(-1, 3, 3), np.repeat(q, len(tris), 0))
    d = np.linalg.norm(allc.reshape(len(q), len(tris), 3) - q[:, None], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(close - q, axis=1), d.min(1), atol=1e-12)
    np.testing.assert_allclose(d[np.arange(len(q)), tri], d.min(1), atol=1e-12)


# ------------------------------------------------------------------ knn_graph


@SETTINGS
@given(st.integers(0, 2**31), st.integers(1, 12))
def test_knn_graph_matches_brute_force(seed, k):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(60, 3))
    g = knn_graph(pts, k)
    assert g.shape == (60 * k, 2)
    assert np.all(g[:, 0] != g[:, 1])
    np.testing.assert_array_equal(g[:, 0], np.repeat(np.arange(60), k))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = np.argsort(d, axis=1)[:, :k]
    np.testing.assert_array_equal(np.sort(g[:, 1].reshape(60, k), 1), np.sort(expected, 1))


def test_knn_graph_coincident_vertices_never_self():
    pts = np.repeat(np.random.default_rng(2).normal(size=(10, 3)), 3, axis=0)  # each point thrice
    g = knn_graph(pts, 4)
    assert np.all(g[:, 0] != g[:, 1])
    assert knn_graph(pts[:1], 3).shape == (0, 2)
