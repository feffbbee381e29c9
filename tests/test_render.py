"""Preview rendering: the z-buffer rasteriser against brute force, and the preview's content."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig import render
from autorig.skeleton import NUM_JOINTS

SETTINGS = settings(max_examples=40, deadline=None)
seeds = st.integers(0, 2**31)
W, H = 40, 30


def covered(img: np.ndarray, background=(1.0, 1.0, 1.0)) -> np.ndarray:
    return np.any(img != np.asarray(background), axis=-1)


@SETTINGS
@given(seeds)
def test_rasterize_covers_the_pixel_centres_inside(seed):
    rng = np.random.default_rng(seed)
    tri = rng.uniform([-5, -5], [W + 5, H + 5], size=(1, 3, 2))
    img = render.rasterize(tri, np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0]]), W, H)
    # brute force: barycentric coordinates of every pixel centre by a 2x2 solve
    j, i = np.mgrid[0:H, 0:W]
    c = np.stack([i + 0.5, j + 0.5], -1).reshape(-1, 2) - tri[0, 0]
    E = np.stack([tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]], 1)
    if abs(np.linalg.det(E)) < 1e-9:
        assert not covered(img).any()
        return
    uv = np.linalg.solve(E, c.T).T
    bary = np.concatenate([1 - uv.sum(1, keepdims=True), uv], 1)
    inside = (bary.min(1) >= 0).reshape(H, W)
    doubtful = (np.abs(bary).min(1) < 1e-6).reshape(H, W)  # centre on an edge: either answer is right
    assert np.array_equal(covered(img)[~doubtful], inside[~doubtful])


@SETTINGS
@given(seeds, st.integers(1, 6))
def test_rasterize_tiled_rectangle_has_no_cracks(seed, n):
    # A rectangle cut into 2 n^2 triangles around jittered interior vertices covers every
    # pixel centre inside it once the whole tiling is drawn: shared edges leave no gaps.
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = 3.3, 2.7, 35.6, 26.2
    gx, gy = np.meshgrid(np.linspace(x0, x1, n + 1), np.linspace(y0, y1, n + 1))
    jit = rng.uniform(-0.3, 0.3, size=(2, n - 1, n - 1)) * np.array([(x1 - x0) / n, (y1 - y0) / n])[:, None, None]
    gx[1:-1, 1:-1] += jit[0]
    gy[1:-1, 1:-1] += jit[1]
    P = np.stack([gx.ravel(), gy.ravel()], 1)
    k = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = k[:-1, :-1].ravel(), k[:-1, 1:].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    img = render.rasterize(P[faces], np.zeros((len(faces), 3)), rng.uniform(0, 0.9, (len(faces), 3)), W, H)
    j, i = np.mgrid[0:H, 0:W]
    inner = (i + 0.5 > x0) & (i + 0.5 < x1) & (j + 0.5 > y0) & (j + 0.5 < y1)
    assert np.array_equal(covered(img), inner)


@pytest.mark.parametrize("order", [[0, 1], [1, 0]])
def test_rasterize_nearest_triangle_wins_per_pixel(order):
    # Two triangles over the same square: A flat at depth 0, B rising from -1 (left) to +1
    # (right). Per-pixel depth puts A in front on the left half and B on the right.
    big = np.array([[0.0, 0.0], [2.0 * W, 0.0], [0.0, 2.0 * H]])  # covers the whole image
    tris = np.stack([big, big])
    depth = np.array([[0.0, 0.0, 0.0], [-1.0, 3.0, -1.0]])  # B: -1 + 2 x / W
    colors = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    img = render.rasterize(tris[order], depth[order], colors[order], W, H)
    centre_x = np.arange(W) + 0.5
    left, right = centre_x < W / 2 - 0.5, centre_x > W / 2 + 0.5
    assert np.all(img[:, left] == [1.0, 0.0, 0.0]) and np.all(img[:, right] == [0.0, 0.0, 1.0])


def test_rasterize_ignores_degenerate_and_offscreen_triangles():
    tris = np.array([[[1, 1], [5, 5], [9, 9]], [[-20, -20], [-10, -20], [-10, -10]],
                     [[np.nan, 0], [3, 0], [0, 3]]], dtype=float)
    img = render.rasterize(tris, np.zeros((3, 3)), np.zeros((3, 3)), W, H)
    assert not covered(img).any()


def test_joint_palette_is_tab20_spread():
    import matplotlib

    tab20 = np.array([matplotlib.colormaps["tab20"](i)[:3] for i in range(20)])
    np.testing.assert_allclose(render.TAB20, tab20, atol=0.5 / 255)
    pal = render.joint_palette()
    assert pal.shape == (NUM_JOINTS, 3) and len(np.unique(pal.round(3), axis=0)) == NUM_JOINTS


@pytest.fixture(scope="module")
def humanoid():
    from autorig.commands.demo import procedural_humanoid

    return procedural_humanoid("walk", target_vertices=2000)


def _panels(path, n):
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    w = img.shape[1] / n
    return img, [img[:, round(k * w):round((k + 1) * w)] for k in range(n)]


def _count(panel, rgb, tol=30):
    return int((np.abs(panel - np.asarray(rgb)).max(-1) <= tol).sum())


def test_rig_preview_shows_the_four_views_with_skeletons(tmp_path, humanoid):
    h = humanoid
    out = render.render_rig_preview(tmp_path / "p.png", h.verts, h.faces, h.joints, h.verts, h.bind_joints,
                                    h.weights, title="walker")
    img, panels = _panels(out, 4)
    assert img.shape == (405, 1408, 3)
    assert (img[0, 0] == 255).all() and (img[-1, -1] == 255).all()
    for k, p in enumerate(panels):
        mesh = np.ptp(p, axis=-1) < 12  # grey shading
        mesh &= p.max(-1) < 235
        bones, dots = _count(p, render.BONE_COLOR), _count(p, render.JOINT_COLOR)
        if k < 3:
            assert mesh.sum() > 2000, k
            assert bones > 100 and dots > 20, (k, bones, dots)
        else:  # weight colours, no skeleton
            assert dots == 0
            hues = np.unique((p[p.max(-1) < 235] // 32), axis=0)
            assert len(hues) > 10
    # Front and side panels share the scale (the body is taller than wide and deep), so their
    # drawn widths (below the titles) are in the ratio of the body's depth to its width.
    cols = [(np.abs(p[45:] - 255).max(-1) > 20).any(0).sum() for p in panels[1:3]]
    ext = np.ptp(np.concatenate([h.verts, h.bind_joints]), axis=0)
    assert ext[1] > ext[[0, 2]].max()
    assert cols[1] / cols[0] == pytest.approx(ext[2] / ext[0], rel=0.1)


def test_strip_has_one_panel_per_frame(tmp_path, humanoid):
    h = humanoid
    frames = [h.verts, h.verts + [0.3, 0.0, 0.0], h.verts + [0.6, 0.0, 0.0]]
    out = render.render_strip(tmp_path / "s.png", frames, h.faces, [h.joints] * 3, labels=["a", "b", "c"])
    img, panels = _panels(out, 3)
    assert img.shape == (304, 792, 3)
    # shared scale: the character moves right from frame to frame
    x = [np.nonzero((np.abs(p - 255).max(-1) > 20)[60:].any(0))[0].mean() for p in panels]
    assert x[0] < x[1] < x[2]
    with pytest.raises(ValueError):
        render.render_strip(tmp_path / "e.png", [], h.faces)


def test_preview_needs_no_matplotlib(tmp_path):
    code = (
        "import sys, numpy as np\n"
        "from autorig.render import render_rig_preview\n"
        "v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])\n"
        "f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])\n"
        "j = np.random.default_rng(0).uniform(0, 1, (22, 3)); w = np.full((4, 22), 1 / 22)\n"
        f"render_rig_preview({str(tmp_path / 'p.png')!r}, v, f, j, v, j, w)\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib was imported'\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
