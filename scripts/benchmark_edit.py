#!/usr/bin/env python
"""Benchmark the viewer's re-rig (``autorig view OUT --edit``) against a full rig, in one run.

    python scripts/benchmark_edit.py [--size 8200] [--repeat 5] [--weights DIR] [--threads N]

The input is benchmark_pipeline.py's reference character (an anny body, else the procedural
humanoid, decimated to ``--size`` vertices and written as an exporter's OBJ). It is rigged
once with ``autorig rig``'s writer into a folder; then, alternating, ``--repeat`` times each:

- **rig**: the same folder rigged again from the OBJ by a warm in-process pipeline with every
  output written (``rig_to_folder``), the baseline: what re-rigging costs without the editor;
- **re-rig**: what the editor's "re-rig" button runs, ``Editor.rig`` with one joint moved
  (all 22 given: no JointNet; the mesh and SDF kept from the first re-rig; outputs written
  into the folder with report.json last), timed around the call as the page waits for it;
- **re-rig, first**: once, a fresh Editor (networks already loaded) whose mesh is not
  cached yet: what the first press costs when the warm-up has not finished.

It prints medians, the re-rig's stages (report.json ``timings_s`` and ``export_timings_s``)
and the ratio to the baseline measured in the same run, with the machine and its load.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=8200, help="vertices of the input (default: 8200)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of each (default: 5)")
    ap.add_argument("--weights", default=None, help="checkpoint folder (default: the shipped weights)")
    ap.add_argument("--threads", type=int, default=max(1, (os.cpu_count() or 1) - 1),
                    help="torch threads, as autorig rig chooses them (default: cores - 1)")
    args = ap.parse_args()

    import numpy as np
    import torch

    from benchmark_pipeline import character, load_average, machine, write_game_obj

    from autorig.commands.rig_folder import DEFAULT_FORMATS, rig_to_folder
    from autorig.pipeline import Pipeline
    from autorig.viewer.edit import Editor

    torch.set_num_threads(args.threads)
    print(f"machine: {machine(args.threads)}")
    print(f"load average at start: {load_average()}")
    with tempfile.TemporaryDirectory(prefix="autorig-bench-edit-") as td:
        td = Path(td)
        v, f, desc = character("walk")
        n = write_game_obj(td / "character.obj", v, f, args.size)
        print(f"input: {desc}, {n} vertices, formats {','.join(DEFAULT_FORMATS)}")
        out = td / "out"
        pipe = Pipeline(weights=args.weights, threads=args.threads)
        t0 = time.perf_counter()
        rig_to_folder(td / "character.obj", out, pipeline=pipe)
        print(f"first rig (networks loaded): {time.perf_counter() - t0:.2f} s")

        editor = Editor(out, threads=args.threads)
        rep = json.loads((out / "report.json").read_text())
        joints = {k: list(j["posed"]) for k, j in rep["joints"].items()}
        H = float(rep["mesh"]["height"])
        joints["LeftForeArm"][1] += 0.02 * H

        first_editor = Editor(out, threads=args.threads)
        _ = first_editor.pipeline(json.loads((out / "report.json").read_text())).models  # networks only
        t0 = time.perf_counter()
        first_editor.rig({"joints": joints})
        first = time.perf_counter() - t0
        editor.warm_up()

        base, rerig, stages, exports = [], [], [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            rig_to_folder(td / "character.obj", td / "again", pipeline=pipe)
            base.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ans = editor.rig({"joints": joints})
            rerig.append(time.perf_counter() - t0)
            r = json.loads((out / "report.json").read_text())
            assert ans["ok"] and np.allclose(r["joints"]["LeftForeArm"]["posed"], joints["LeftForeArm"], atol=1e-6)
            stages.append(r["timings_s"])
            exports.append(r["export_timings_s"])

    med = statistics.median
    print(f"load average at end: {load_average()}")
    print()
    print("| figure (median of %d, %d-vertex OBJ) | seconds |" % (args.repeat, n))
    print("|---|---:|")
    print(f"| full rig, warm in-process pipeline, every output written (baseline) | {med(base):.3f} |")
    print(f"| viewer re-rig (Editor.rig: 22 joints given, mesh and SDF kept), every output written | "
          f"{med(rerig):.3f} ({med(rerig) / med(base):.2f}x the baseline) |")
    print(f"| viewer re-rig, first press (mesh and SDF not cached yet) | {first:.3f} |")
    keys = [k for k in stages[0] if k != "total"]
    print("re-rig stages: " + ", ".join(f"{k} {med([s[k] for s in stages]):.3f}" for k in keys)
          + f"; total {med([s['total'] for s in stages]):.3f}")
    print("re-rig exports: " + ", ".join(f"{k} {med([e[k] for e in exports]):.3f}" for k in exports[0]))
    print(f"target <= 2 s: {'met' if med(rerig) <= 2.0 else 'not met'} on this machine under this load")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
