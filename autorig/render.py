"""Preview images: shaded orthographic views of meshes, skeletons and skin weights.

Meshes are drawn by a small z-buffer rasteriser in numpy (flat Lambert shading, no
antialiasing, as the matplotlib polygons were); bones and joints are drawn by Pillow at
twice the resolution and filtered down (antialiased), titles and the PNG file also come
from Pillow. matplotlib did this before, but importing it and pushing tens of
thousands of polygons through its artists cost about 1 s of every fresh ``autorig
rig`` process; this takes a small fraction of that. Pillow is imported lazily.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from autorig.skeleton import NUM_JOINTS, PARENTS

#: View name -> (3, 3) matrix whose rows are screen-right, screen-up and towards-camera,
#: in the Y-up canonical frame (the character faces +Z in its bind pose).
VIEWS: dict[str, np.ndarray] = {
    "front": np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]),
    "side": np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]]),  # from the character's left
    "back": np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]]),
    "three_quarter": np.array([[0.7071, 0, 0.7071], [0, 1.0, 0], [-0.7071, 0, 0.7071]]),
}

#: matplotlib's "tab20" qualitative colours (0-255), kept here so colouring needs no matplotlib.
TAB20 = np.array([
    [31, 119, 180], [174, 199, 232], [255, 127, 14], [255, 187, 120], [44, 160, 44],
    [152, 223, 138], [214, 39, 40], [255, 152, 150], [148, 103, 189], [197, 176, 213],
    [140, 86, 75], [196, 156, 148], [227, 119, 194], [247, 182, 210], [127, 127, 127],
    [199, 199, 199], [188, 189, 34], [219, 219, 141], [23, 190, 207], [158, 218, 229],
]) / 255.0

#: Output scale: the panel sizes are those of the former matplotlib figures (inches at 110 dpi).
DPI = 110
#: Bones and joints are drawn this many times larger and box-filtered down (antialiasing).
SUPERSAMPLE = 2
BASE_COLOR = (0.72, 0.74, 0.78)
BONE_COLOR = (220, 20, 60)  # crimson
JOINT_COLOR = (255, 215, 0)  # gold
_LIGHT = np.array([0.35, 0.45, 0.82]) / np.linalg.norm([0.35, 0.45, 0.82])
# Samples a rasteriser chunk may hold (candidates x pixels); bounds its memory on big triangles.
_CHUNK = 1 << 21


def joint_palette() -> np.ndarray:
    """(22, 3) distinct RGB colours in [0, 1], one per joint, left/right sides in related hues."""
    extra = np.array([[0.35, 0.35, 0.35], [0.8, 0.8, 0.2]])
    pal = np.concatenate([TAB20, extra])[:NUM_JOINTS]
    # Spread neighbouring joints apart so adjacent bones differ in colour.
    order = np.array([0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 20, 21])
    return pal[order]


def weight_face_colors(weights: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) face colours blending each vertex's joint colours by its skin weights."""
    vc = np.asarray(weights, dtype=np.float64) @ joint_palette()
    return vc[np.asarray(faces)].mean(1)


def face_intensity(view_tri: np.ndarray) -> np.ndarray:
    """(F,) two-sided Lambert intensity in [0.25, 1] of view-space triangles (F, 3, 3).

    Two-sided, so back faces of open meshes and flipped triangles still read.
    """
    n = np.cross(view_tri[:, 1] - view_tri[:, 0], view_tri[:, 2] - view_tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-20
    return 0.25 + 0.75 * np.abs(n @ _LIGHT)


def rasterize(tri: np.ndarray, depth: np.ndarray, colors: np.ndarray, width: int, height: int,
              background=(1.0, 1.0, 1.0), image: np.ndarray | None = None) -> np.ndarray:
    """Z-buffer triangles into an RGB image; each pixel shows its nearest triangle's colour.

    A pixel is covered when its centre ``(i + 0.5, j + 0.5)`` lies inside a triangle
    (edges included, so a closed mesh leaves no cracks); depth is interpolated per pixel.

    Args:
        tri: (F, 3, 2) vertex positions in pixels, x right and y down.
        depth: (F, 3) per-vertex depth, larger is nearer.
        colors: (F, 3) RGB per triangle, in [0, 1] or in the units of ``image``.
        width, height: image size in pixels.
        background: RGB of uncovered pixels (when ``image`` is None).
        image: optional C-contiguous (height, width, 3) image (any dtype) drawn over in place.
    Returns:
        (height, width, 3) image: ``image``, or a new float64 one.
    """
    tri = np.asarray(tri, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    colors = np.asarray(colors)
    if image is None:
        image = np.empty((height, width, 3))
        image[:] = background
    elif image.shape != (height, width, 3) or not image.flags.c_contiguous:
        raise ValueError(f"image must be a C-contiguous ({height}, {width}, 3) array, not {image.shape}")
    x, y = tri[..., 0], tri[..., 1]
    area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    # columns/rows whose centres can fall inside each triangle's bounding box
    i0 = np.maximum(np.ceil(x.min(1) - 0.5), 0)
    i1 = np.minimum(np.floor(x.max(1) - 0.5), width - 1)
    j0 = np.maximum(np.ceil(y.min(1) - 0.5), 0)
    j1 = np.minimum(np.floor(y.max(1) - 0.5), height - 1)
    with np.errstate(invalid="ignore"):
        ok = (np.abs(area) > 1e-12) & (i1 >= i0) & (j1 >= j0) & np.isfinite(area) & np.isfinite(depth).all(1)
    faces = np.nonzero(ok)[0]
    if len(faces) == 0:
        return image
    x, y, area, depth = x[faces], y[faces], area[faces], depth[faces]
    i0, j0 = i0[faces].astype(np.int64), j0[faces].astype(np.int64)
    nx, ny = i1[faces].astype(np.int64) - i0 + 1, j1[faces].astype(np.int64) - j0 + 1
    # Barycentric coordinates are affine in the pixel centre: w_k = a_k + b_k (i - i0) + c_k (j - j0).
    cx0, cy0 = i0 + 0.5, j0 + 0.5
    coef = []
    for k in range(3):
        u, v = (k + 1) % 3, (k + 2) % 3
        b = (y[:, u] - y[:, v]) / area
        c = (x[:, v] - x[:, u]) / area
        a = ((x[:, u] - cx0) * (y[:, v] - cy0) - (x[:, v] - cx0) * (y[:, u] - cy0)) / area
        coef.append((a, b, c))
    zc = [sum(coef[k][m] * depth[:, k] for k in range(3)) for m in range(3)]  # depth is affine too
    # Triangles are grouped by bounding-box size (powers of two per axis), one offset grid per group.
    bx = np.ceil(np.log2(nx)).astype(np.int64)
    by = np.ceil(np.log2(ny)).astype(np.int64)
    group = bx * 64 + by
    pix_parts, z_parts, f_parts = [], [], []
    tol = -1e-9  # edges shared by two triangles belong to both: no cracks between them
    for g in np.unique(group):
        sx, sy = 1 << int(g // 64), 1 << int(g % 64)
        dy, dx = np.divmod(np.arange(sx * sy), sx)
        members = np.nonzero(group == g)[0]
        step = max(1, _CHUNK // (sx * sy))
        for c in range(0, len(members), step):
            m = members[c:c + step]
            inside = (dx < nx[m, None]) & (dy < ny[m, None])
            for a, b, cc in coef:
                inside &= a[m, None] + b[m, None] * dx + cc[m, None] * dy >= tol
            k, p = np.nonzero(inside)
            if len(k) == 0:
                continue
            mk, ddx, ddy = m[k], dx[p], dy[p]
            z_parts.append(zc[0][mk] + zc[1][mk] * ddx + zc[2][mk] * ddy)
            pix_parts.append((j0[mk] + ddy) * width + i0[mk] + ddx)
            f_parts.append(faces[mk])
    if not pix_parts:
        return image
    pix, z, fid = np.concatenate(pix_parts), np.concatenate(z_parts), np.concatenate(f_parts)
    zbuf = np.full(width * height, -np.inf)
    np.maximum.at(zbuf, pix, z)
    win = z >= zbuf[pix]
    # Ties (shared edges at equal depth) go to the higher face index: deterministic.
    fbuf = np.full(width * height, -1, dtype=np.int64)
    np.maximum.at(fbuf, pix[win], fid[win])
    hit = np.nonzero(fbuf >= 0)[0]
    flat = image.reshape(-1, 3)
    flat[hit] = colors[fbuf[hit]]
    return image


class _Panel:
    """Maps world points in one view onto a square drawing area of the canvas."""

    def __init__(self, view: str, points: np.ndarray, left: float, top: float, size: float, pad: float = 0.05):
        self.view = VIEWS[view]
        p = np.asarray(points, dtype=np.float64) @ self.view.T
        lo, hi = p[:, :2].min(0), p[:, :2].max(0)
        self.centre = 0.5 * (lo + hi)
        self.radius = 0.5 * float((hi - lo).max()) * (1 + pad) + 1e-9
        self.left, self.top, self.size = left, top, size

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) canvas pixels (x right, y down) and (N,) depth (larger nearer) of (N, 3) points."""
        p = np.asarray(points, dtype=np.float64) @ self.view.T
        scale = self.size / (2 * self.radius)
        px = self.left + (p[:, 0] - self.centre[0] + self.radius) * scale
        py = self.top + (self.centre[1] + self.radius - p[:, 1]) * scale
        return np.stack([px, py], 1), p[:, 2]


class _Canvas:
    """A row of square panels with optional titles, saved as PNG."""

    def __init__(self, ncols: int, panel: float, title: str | None):
        self.ncols = ncols
        self.width = round(panel * ncols * DPI)
        self.height = round(panel * 1.15 * DPI)
        self.panel_w = self.width / ncols
        self.title = title
        self.head = 22 if title else 4  # rows above the panels (figure title)
        self.label = 20  # rows above each drawing (panel title)
        self.image = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        self.labels: list[tuple[float, str]] = []
        # bones are drawn by Pillow after all meshes, over them
        self._skeletons: list[tuple[np.ndarray, list[int], float]] = []

    def panel(self, col: int, view: str, points: np.ndarray, label: str | None = None) -> _Panel:
        margin = 6
        size = min(self.panel_w - 2 * margin, self.height - self.head - self.label - margin)
        left = col * self.panel_w + 0.5 * (self.panel_w - size)
        if label:
            self.labels.append((col * self.panel_w + 0.5 * self.panel_w, label))
        return _Panel(view, points, left, self.head + self.label, size)

    def mesh(self, pan: _Panel, verts: np.ndarray, faces: np.ndarray, face_colors: np.ndarray | None = None) -> None:
        """Shade and rasterise a mesh (V, 3), (F, 3) into ``pan``; ``face_colors`` (F, 3) or uniform grey."""
        verts = np.asarray(verts, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            return
        xy, z = pan.project(verts)
        inten = face_intensity((verts @ pan.view.T)[faces])
        col = np.broadcast_to(np.asarray(BASE_COLOR, dtype=np.float64), (len(faces), 3)) if face_colors is None \
            else np.asarray(face_colors, dtype=np.float64)
        rgb = np.round(np.clip(col * inten[:, None], 0.0, 1.0) * 255).astype(np.uint8)
        rasterize(xy[faces], z[faces], rgb, self.width, self.height, image=self.image)

    def skeleton(self, pan: _Panel, joints: np.ndarray, parents: Sequence[int] = PARENTS, size: float = 10.0) -> None:
        """Bones and joints of (J, 3) ``joints`` over everything else; ``size`` is the dot area in pt^2."""
        xy, _ = pan.project(joints)
        self._skeletons.append((xy, list(parents), size))

    def save(self, path: str | Path) -> Path:
        from PIL import Image, ImageDraw

        ss = SUPERSAMPLE
        img = Image.fromarray(self.image, "RGB")
        img = img.resize((self.width * ss, self.height * ss), Image.Resampling.NEAREST)
        draw = ImageDraw.Draw(img)
        pt = DPI / 72.0 * ss  # canvas pixels per point
        for xy, parents, size in self._skeletons:
            xy = xy * ss
            lw = max(1, round(1.6 * pt))
            for c, par in enumerate(parents):
                if par >= 0:
                    draw.line([tuple(xy[par]), tuple(xy[c])], fill=BONE_COLOR, width=lw)
                    for end in (xy[par], xy[c]):  # round caps
                        draw.ellipse([end[0] - lw / 2, end[1] - lw / 2, end[0] + lw / 2, end[1] + lw / 2],
                                     fill=BONE_COLOR)
            r = 0.5 * np.sqrt(size) * pt
            edge = max(1, round(0.4 * pt))
            for x, y in xy:
                draw.ellipse([x - r, y - r, x + r, y + r], fill=JOINT_COLOR, outline=(0, 0, 0), width=edge)
        img = img.reduce(ss)  # box filter: the mesh pixels come back unchanged, the bones antialiased
        draw = ImageDraw.Draw(img)
        for cx, text in self.labels:
            _text(draw, cx, self.head + 3, text, 9)
        if self.title:
            _text(draw, self.width / 2, 4, self.title, 10)
        path = Path(path)
        img.save(path, format="PNG")
        return path


def _font(points: float):
    from PIL import ImageFont

    px = round(points * DPI / 72.0)
    try:
        return ImageFont.load_default(size=px)
    except (TypeError, OSError, ImportError):  # Pillow < 10.1 or no FreeType: the bitmap font
        return ImageFont.load_default()


def _text(draw, cx: float, top: float, text: str, points: float) -> None:
    font = _font(points)
    x0, _, x1, _ = draw.textbbox((0, 0), text, font=font)
    draw.text((cx - 0.5 * (x1 - x0) - x0, top), text, fill=(0, 0, 0), font=font)


def render_rig_preview(path: str | Path, posed_verts: np.ndarray, faces: np.ndarray, posed_joints: np.ndarray,
                       unposed_verts: np.ndarray, bind_joints: np.ndarray, weights: np.ndarray,
                       title: str | None = None) -> Path:
    """Four panels: input with its predicted skeleton, unposed front and side, weights.

    Args:
        posed_verts: (V, 3) the input mesh (Y up).
        faces: (F, 3).
        posed_joints: (22, 3) predicted joints on the input.
        unposed_verts: (V, 3) the T-pose mesh.
        bind_joints: (22, 3) the bind skeleton.
        weights: (V, 22) skin weights.
    """
    cv = _Canvas(4, 3.2, title)
    pan = cv.panel(0, "front", np.concatenate([posed_verts, posed_joints]), "input + predicted joints")
    cv.mesh(pan, posed_verts, faces)
    cv.skeleton(pan, posed_joints)
    for col, view, name in ((1, "front", "unposed (front)"), (2, "side", "unposed (side)")):
        pan = cv.panel(col, view, np.concatenate([unposed_verts, bind_joints]), name)
        cv.mesh(pan, unposed_verts, faces)
        cv.skeleton(pan, bind_joints, size=6.0)
    pan = cv.panel(3, "front", unposed_verts, "skin weights")
    cv.mesh(pan, unposed_verts, faces, face_colors=weight_face_colors(weights, faces))
    return cv.save(path)


def render_strip(path: str | Path, frames: Sequence[np.ndarray], faces: np.ndarray,
                 joints: Sequence[np.ndarray] | None = None, view: str = "front",
                 labels: Sequence[str] | None = None, title: str | None = None) -> Path:
    """A row of posed frames on a shared scale (for animation previews).

    Args:
        frames: N arrays (V, 3) of posed vertices.
        faces: (F, 3).
        joints: optional N arrays (22, 3) drawn over each frame.
    """
    n = len(frames)
    if n == 0:
        raise ValueError("render_strip needs at least one frame")
    cv = _Canvas(n, 2.4, title)
    allp = np.concatenate([np.asarray(f) for f in frames])
    for i, v in enumerate(frames):
        pan = cv.panel(i, view, allp, labels[i] if labels is not None else None)
        cv.mesh(pan, v, faces)
        if joints is not None:
            cv.skeleton(pan, joints[i], size=4.0)
    return cv.save(path)
