#!/usr/bin/env python
"""A PNG contact sheet of random samples of a built dataset: posed mesh + ground-truth joints.

    python scripts/contact_sheet.py DATASET_DIR -o docs/contact_sheet.png [--split train] [--n 24] [--seed 0]

``--game-assets`` instead puts real rigged characters (``--characters`` files) beside
anny bodies randomised by :mod:`autorig.data.augment`, each posed by a random pose with
LBS as the builder does; connected shells get their own colours and open borders are
drawn in orange:

    python scripts/contact_sheet.py --game-assets --characters F1.fbx F2.fbx ... \
        --anny 12 -o docs/contact_sheet_game_assets.png
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", nargs="?")
    ap.add_argument("-o", "--output", default="docs/contact_sheet.png")
    ap.add_argument("--split", default="train")
    ap.add_argument("--n", type=int, default=24)
    ap.add_argument("--cols", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--game-assets", action="store_true",
                    help="real characters beside randomised anny bodies instead of a dataset's samples")
    ap.add_argument("--characters", nargs="*", default=[], help="rigged FBX/GLB files (--game-assets)")
    ap.add_argument("--anny", type=int, default=12, help="randomised anny bodies (--game-assets)")
    ap.add_argument("--max-vertices", type=int, default=8000, help="the builder's mesh.max_vertices (--game-assets)")
    args = ap.parse_args(argv)
    if args.game_assets:
        return game_assets(args)
    if args.root is None:
        print("contact_sheet: error: a dataset folder is required without --game-assets", file=sys.stderr)
        return 1

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from autorig.data.dataset import SampleIndex, load_shard
    from autorig.skeleton import PARENTS

    index = SampleIndex(args.root, args.split)
    if len(index) == 0:
        print(f"contact_sheet: error: no samples in {args.root}/{args.split}", file=sys.stderr)
        return 1
    rng = np.random.default_rng(args.seed)
    picks = rng.choice(len(index), size=min(args.n, len(index)), replace=False)
    rows = int(np.ceil(len(picks) / args.cols))
    fig = plt.figure(figsize=(2.6 * args.cols, 3.2 * rows))
    cache: dict = {}
    for i, s in enumerate(picks):
        path, k = index[int(s)]
        if path not in cache:
            cache = {path: load_shard(path, ["verts", "joints", "faces", "character", "clips", "stylised"])}
        d = cache[path]
        v, j, f = d["verts"][k], d["joints"][k], d["faces"]
        ax = fig.add_subplot(rows, args.cols, i + 1, projection="3d")
        # Data is Y-up; matplotlib's 3D axes are Z-up: plot (x, z, y).
        tri = v[:, [0, 2, 1]][f]
        light = np.array([0.3, -0.6, 0.75])
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        shade = 0.35 + 0.6 * np.clip(np.abs(n @ light), 0, 1)
        colors = np.stack([shade * 0.75, shade * 0.8, shade * 0.9, np.full_like(shade, 0.35)], 1)
        ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors="none"))
        jj = j[:, [0, 2, 1]]
        for c, p in enumerate(PARENTS):
            if p >= 0:
                ax.plot(*zip(jj[p], jj[c]), color="crimson", lw=1.2)
        ax.scatter(*jj.T, color="black", s=5, depthshade=False)
        ax.set_xlim(-0.5, 0.5), ax.set_ylim(-0.5, 0.5), ax.set_zlim(0, 1)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=12, azim=-70)
        ax.set_axis_off()
        tag = "stylised" if bool(d["stylised"]) else "plain"
        ax.set_title(f"{str(d['character'])} ({tag})\n{str(d['clips'][k])}", fontsize=6.5)
    fig.suptitle(f"{len(picks)} random {args.split} samples of {Path(args.root).name} "
                 f"(network frame; red: ground-truth skeleton)", fontsize=9)
    fig.tight_layout()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)
    return 0


#: Augmentation probabilities for the sheet: higher than a data config's, to show every step.
SHOWCASE = {"prob": 1.0, "shells": 0.7, "holes": 0.5, "lowpoly": 0.6, "soup": 0.3, "sheets": 0.5,
            "proportions": 0.6, "nonuniform_scale": 0.5}


def _posed(char, pose_rng, poses):
    """The builder's posing: random pose, LBS of the rest mesh, network-frame normalisation."""
    from autorig.geometry.kinematics import lbs, lbs_matrices, local_to_global, posed_joints_from_rotations
    from autorig.geometry.normalize import fit_normalization
    from autorig.skeleton import PARENTS

    L = np.asarray(poses.sample(int(pose_rng.integers(len(poses)))).local_rot, dtype=np.float64)
    G = np.asarray(local_to_global(L, list(PARENTS)))
    pj = np.asarray(posed_joints_from_rotations(G, char.rest_joints, list(PARENTS)))
    pv = np.asarray(lbs(char.rest_verts, char.weights, lbs_matrices(G, pj, char.rest_joints)))
    norm = fit_normalization(pv, up_axis="Y")
    return norm.apply(pv), norm.apply(pj)


def _shells_and_borders(v, f):
    """Per-face shell label (welded by position, so soups still count as one surface) and
    the open border edges (used by one face only)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    _, weld = np.unique(np.round(v, 6), axis=0, return_inverse=True)
    fw = weld.reshape(-1)[f]
    n = int(fw.max()) + 1
    A = sp.coo_matrix((np.ones(fw.size), (fw.ravel(), np.roll(fw, 1, axis=1).ravel())), shape=(n, n))
    _, lab = connected_components(A, directed=False)
    e = np.sort(np.concatenate([fw[:, [0, 1]], fw[:, [1, 2]], fw[:, [2, 0]]]), axis=1)
    uniq, idx, cnt = np.unique(e, axis=0, return_index=True, return_counts=True)
    first_vertex = {}
    for k, w in enumerate(weld.reshape(-1)):
        first_vertex.setdefault(int(w), k)
    border = uniq[cnt == 1]
    rep = np.array([first_vertex[int(i)] for i in range(n)])
    return lab[fw[:, 0]], rep[border]


def _draw(ax, v, j, f, title):
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    from autorig.skeleton import PARENTS

    shell, border = _shells_and_borders(v, f)
    sizes = np.bincount(shell)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes)] = np.arange(len(sizes))
    palette = np.array([[0.62, 0.68, 0.8], [0.95, 0.72, 0.3], [0.45, 0.78, 0.5], [0.85, 0.5, 0.75],
                        [0.5, 0.8, 0.85], [0.9, 0.55, 0.45], [0.7, 0.65, 0.95], [0.8, 0.8, 0.45]])
    base = palette[rank[shell] % len(palette)]
    tri = v[:, [0, 2, 1]][f]
    light = np.array([0.3, -0.6, 0.75])
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.45 + 0.55 * np.clip(np.abs(n @ light), 0, 1)
    colors = np.concatenate([base * shade[:, None], np.full((len(f), 1), 0.45)], 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors="none"))
    if len(border):
        ax.add_collection3d(Line3DCollection(v[:, [0, 2, 1]][border], colors="darkorange", linewidths=0.6))
    jj = j[:, [0, 2, 1]]
    for c, p in enumerate(PARENTS):
        if p >= 0:
            ax.plot(*zip(jj[p], jj[c]), color="crimson", lw=1.2)
    ax.scatter(*jj.T, color="black", s=5, depthshade=False)
    ax.set_xlim(-0.5, 0.5), ax.set_ylim(-0.5, 0.5), ax.set_zlim(0, 1)
    ax.set_box_aspect((1, 1, 1), zoom=1.35)
    ax.view_init(elev=12, azim=-60)
    ax.set_axis_off()
    ax.set_title(title, fontsize=7)
    return int(len(sizes)), int(len(border))


def _short(rec) -> str:
    names = {"proportions": str(rec.get("proportions", "")), "nonuniform_scale": "xz-scale",
             "shells": "+".join(rec.get("shells", [])) or "shells", "sheets": "+".join(rec.get("sheets", [])) or "sheets",
             "lowpoly": "lowpoly", "holes": f"holes x{len(rec.get('holes', []))}", "soup": f"soup:{rec.get('soup', '')}"}
    parts = [names[s] for s in rec.get("applied", [])]
    lines, cur = [], ""
    for p in parts or ["(none)"]:
        if cur and len(cur) + len(p) > 30:
            lines.append(cur)
            cur = ""
        cur = f"{cur}, {p}" if cur else p
    return "\n".join(lines + [cur])


def game_assets(args) -> int:
    """Real rigged characters (first rows) beside randomised anny bodies (following rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from autorig.data.augment import augment_character
    from autorig.data.build import decimate_character
    from autorig.data.characters import AnnySource, load_rigged_character
    from autorig.data.poses import RandomPoseSource

    poses = RandomPoseSource(args.seed, 200, mix=((1.0, "natural"),))
    pose_rng = np.random.default_rng(args.seed)
    panels = []
    for path in args.characters:
        try:
            c = load_rigged_character(path)
        except Exception as e:  # a file the loader cannot read yet is left out, not fatal
            print(f"contact_sheet: skipping {path}: {type(e).__name__}: {e}", file=sys.stderr)
            continue
        v, f, w = decimate_character(c, args.max_vertices)
        panels.append(("real", c.replace(rest_verts=v, faces=f, weights=w), f"real: {Path(path).stem}"))
    n_real = len(panels)
    src = AnnySource()
    for k in range(args.anny):
        rng = np.random.default_rng([args.seed, k])
        body = src.random_character(rng, f"anny_{k}")
        c, rec = augment_character(body, rng, SHOWCASE, max_vertices=args.max_vertices)
        v, f, w = decimate_character(c, args.max_vertices)
        panels.append(("anny", c.replace(rest_verts=v, faces=f, weights=w), f"anny {k}: {_short(rec)}"))
    if not panels:
        print("contact_sheet: error: nothing to draw", file=sys.stderr)
        return 1
    cols = args.cols
    real_rows = int(np.ceil(n_real / cols))
    rows = real_rows + int(np.ceil((len(panels) - n_real) / cols))
    fig = plt.figure(figsize=(2.7 * cols, 3.0 * rows))
    for i, (group, c, title) in enumerate(panels):
        slot = i if group == "real" else real_rows * cols + (i - n_real)
        ax = fig.add_subplot(rows, cols, slot + 1, projection="3d")
        v, j = _posed(c, pose_rng, poses)
        shells, borders = _draw(ax, v, j, c.faces, "")
        ax.set_title(f"{title}\n{len(v)} verts, {shells} shells, {borders} open edges", fontsize=6.5)
    fig.suptitle(f"Top {real_rows} row(s): real game characters; below: anny bodies randomised toward game assets "
                 f"(autorig.data.augment).\nRandom poses, LBS ground truth; shells coloured, open borders orange, "
                 f"red: ground-truth skeleton", fontsize=9)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=1.0 - 1.0 / (3.0 * rows), wspace=0.0, hspace=0.12)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
