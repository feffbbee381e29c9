"""What the exports cost and how faithfully a real client reads them back.

For each input: rig it once (shipped weights) writing rigged.glb and rigged.fbx, then
import each file into Blender with its own importer and measure, at the ``input_pose``
frame, the armature-deformed mesh against the input mesh (symmetric Hausdorff and mean
nearest-vertex distance, as fractions of the input height). Prints file sizes, the
seconds each writer took (``--format fbx`` adds the FBX writer's time: a Blender child
process importing the GLB and exporting FBX) and the machine. Needs bpy (the ``fbx`` extra).

    python scripts/benchmark_export.py ../shared/data/characters/kaykit_adventurers/Knight.glb ...
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _errors(pts: np.ndarray, ref: np.ndarray, h: float) -> tuple[float, float]:
    from scipy.spatial import cKDTree

    d1 = cKDTree(ref).query(pts)[0]
    d2 = cKDTree(pts).query(ref)[0]
    return float(max(d1.max(), d2.max()) / h), float(0.5 * (d1.mean() + d2.mean()) / h)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)

    from autorig.commands.rig_folder import rig_to_folder
    from autorig.io.fbx_export import bpy_available, inspect_in_blender
    from autorig.pipeline import Pipeline

    if not bpy_available():
        print("needs bpy: pip install -e \".[fbx]\"", file=sys.stderr)
        return 1
    pipe = Pipeline(weights=None, threads=1)
    rows = []
    print(f"machine: {platform.platform()}, python {platform.python_version()}")
    print("H: Hausdorff, mean: mean nearest-vertex distance, both in input heights, Blender vs input")
    print(f"{'input':34s} {'prims':>5s} {'glb KB':>7s} {'fbx KB':>7s} {'glb s':>6s} {'fbx s':>6s} "
          f"{'glb H':>9s} {'glb mean':>9s} {'fbx H':>9s} {'fbx mean':>9s}")
    for src in args.inputs:
        src = Path(src)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "out"
            t0 = time.perf_counter()
            result, _, report = rig_to_folder(src, out, formats=["glb", "fbx", "json"], pipeline=pipe)
            wall = time.perf_counter() - t0
            h = float(np.ptp(result.input_verts[:, 1]))
            row = {"input": str(src), "primitives": len(result.look.primitives) if result.look else 1,
                   "rig_s": wall, "export_s": report["export_timings_s"]}
            for name in ("rigged.glb", "rigged.fbx"):
                info = inspect_in_blender(out / name, frames=[0.0], action="input_pose")
                hd, mean = _errors(np.asarray(info["deformed"][0]), result.input_verts, h)
                row[name] = {"bytes": (out / name).stat().st_size, "hausdorff": hd, "mean": mean,
                             "bones": len(info["bones"]), "uv_layers": sum(len(m["uv_layers"]) for m in info["meshes"]),
                             "materials": len({n for m in info["meshes"] for n in m["materials"]})}
        rows.append(row)
        e = row["export_s"]
        print(f"{src.name[:34]:34s} {row['primitives']:5d} {row['rigged.glb']['bytes'] / 1024:7.0f} "
              f"{row['rigged.fbx']['bytes'] / 1024:7.0f} {e['rigged.glb']:6.2f} {e['rigged.fbx']:6.2f} "
              f"{row['rigged.glb']['hausdorff']:9.2e} {row['rigged.glb']['mean']:9.2e} "
              f"{row['rigged.fbx']['hausdorff']:9.2e} {row['rigged.fbx']['mean']:9.2e}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
