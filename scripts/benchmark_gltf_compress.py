#!/usr/bin/env python
"""``--compress draco|meshopt`` on real characters: file size, write time and read time
against the uncompressed rigged.glb, measured in the same run.

    python scripts/benchmark_gltf_compress.py [--files GLOB] [--limit N] [--repeat N]

For each file (default: ``../shared/data/characters/valid_avatars/*.glb``) the character is
loaded as the training data takes it (``load_rigged_character``: its mesh, the 22 joints and
their skin weights) and written by :func:`autorig.io.gltf.write_rigged_glb` three times:
plain, Draco and meshopt (the geometry of a rigged.glb; no textures, which both store as
they are). Each write and each read back (``load_rigged``, no animation, the decoded-view
cache cleared) is timed, best of ``--repeat``. The largest position error of the decoded
file against the plain one is printed as a share of the height (vertices matched by position).

Prints one line per file and the totals, with each method's size and times as ratios to
plain's.
"""
from __future__ import annotations

import argparse
import glob
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

METHODS = (None, "draco", "meshopt")


def best(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def read(path: Path):
    from autorig.io import gltf_doc
    from autorig.io.character import load_rigged

    gltf_doc._DECODED.clear()  # time the decoder, not the cache of decoded views
    return load_rigged(path, anim=False)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--files", default=str(ROOT.parent / "shared" / "data" / "characters" / "valid_avatars" / "*.glb"))
    ap.add_argument("--limit", type=int, default=None, help="only the first N files")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    from scipy.spatial import cKDTree

    from autorig.data.characters import load_rigged_character
    from autorig.io.gltf import write_rigged_glb

    files = sorted(Path(p) for p in glob.glob(args.files))[: args.limit]
    if not files:
        print(f"no files match {args.files}", file=sys.stderr)
        return 1
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}; "
          f"{len(files)} files, best of {args.repeat}")
    tot = {m: np.zeros(3) for m in METHODS}  # bytes, write s, read s
    worst = {m: 0.0 for m in METHODS}
    with tempfile.TemporaryDirectory() as tmp:
        for f in files:
            c = load_rigged_character(f)
            row = []
            plain = None
            for m in METHODS:
                out = Path(tmp) / f"{m}.glb"
                tw = best(lambda: write_rigged_glb(out, c.rest_verts, c.faces, c.weights, c.rest_joints, compress=m),
                          args.repeat)
                tr = best(lambda: read(out), args.repeat)
                rig = read(out)
                if plain is None:
                    plain = rig
                    err = 0.0
                else:
                    err = float(cKDTree(plain.rest_verts).query(rig.rest_verts)[0].max()) / plain.height()
                worst[m] = max(worst[m], err)
                size = out.stat().st_size
                tot[m] += (size, tw, tr)
                row.append(f"{m or 'plain'} {size / 1e6:.2f} MB, write {tw:.2f} s, read {tr:.2f} s"
                           + (f", err {err:.1e} H" if m else ""))
            print(f"{f.name}: {len(c.rest_verts)} vertices, {len(c.faces)} faces; " + "; ".join(row), flush=True)
    p = tot[None]
    print(f"total plain: {p[0] / 1e6:.1f} MB, write {p[1]:.1f} s, read {p[2]:.1f} s")
    for m in METHODS[1:]:
        t = tot[m]
        print(f"total {m}: {t[0] / 1e6:.1f} MB ({t[0] / p[0]:.2f}x plain), write {t[1]:.1f} s ({t[1] / p[1]:.1f}x), "
              f"read {t[2]:.1f} s ({t[2] / p[2]:.1f}x); largest position error {worst[m]:.1e} of the height")
    return 0


if __name__ == "__main__":
    sys.exit(main())
