"""Time the self-check's pieces on an 8K-vertex rig (the issue's budget: <= 0.2 s for the checks).

    python scripts/benchmark_selfcheck.py [--vertices 8000] [--repeat 5]

The rig is the procedural humanoid skinned from its T-pose into the ``walk`` pose with its
own weights (so the unposing is exact), plus a copy whose torso vertices along the upper arms
are skinned to the arms (what the repair is for). Every figure is the median of ``--repeat``
runs in this process, printed beside the inverse LBS of the same mesh (the pipeline's unpose
stage, measured in the same run) as the baseline ratio.
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def median_s(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vertices", type=int, default=8000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO / "tests"))
    from test_selfcheck import ARMS_DOWN, ArmOnTorso, lbs_posed

    from autorig.commands.demo import POSES
    from autorig.geometry.kinematics import filter_weights, inverse_lbs, lbs_matrices
    from autorig.geometry.mesh_ops import mesh_edges
    from autorig.selfcheck import checks as C
    from autorig.selfcheck.repair import repair_weights
    from autorig.selfcheck.verdict import judge, load_rules

    rows = []
    for name, pose, bad in (("walk, exact rig", POSES["walk"], False), ("arms down, torso on arms", ARMS_DOWN, True)):
        char, _ = lbs_posed(pose, n=args.vertices)
        w = ArmOnTorso(char).bad_weights if bad else np.asarray(char.weights, dtype=np.float64)
        w = np.asarray(filter_weights(w))
        Mx = lbs_matrices(char.global_rot, char.joints, char.bind_joints)
        un = np.asarray(inverse_lbs(char.verts, w, Mx))
        faces = np.asarray(char.faces)
        edges = mesh_edges(faces)
        pairs = C.adjacent_face_pairs(faces)
        rules = load_rules()
        base = median_s(lambda: inverse_lbs(char.verts, w, Mx), args.repeat)

        def checks():
            c = C.compute_checks(char.verts, un, faces, edges, w, char.joints, char.bind_joints, np.zeros(22),
                                 0.03, peak=np.ones(22), view_joints=np.repeat(char.joints[None], 8, 0),
                                 view_radius=0.05, pairs=pairs)
            return judge(c.values(), rules)

        topo = median_s(lambda: (mesh_edges(faces), C.adjacent_face_pairs(faces)), args.repeat)
        chk = median_s(checks, args.repeat)
        rep = median_s(lambda: repair_weights(char.verts, un, edges, w, faces=faces, joints=char.joints),
                       args.repeat)
        rows.append((name, len(char.verts), base, topo, chk, rep, checks().verdict))
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"median of {args.repeat}")
    print(f"{'rig':<28} {'verts':>6} {'inverse LBS':>12} {'topology':>16} {'checks+verdict':>18} "
          f"{'repair round':>18} verdict")
    for name, n, base, topo, chk, rep, v in rows:
        print(f"{name:<28} {n:>6} {base * 1e3:>9.1f} ms {topo * 1e3:>7.1f} ms {topo / base:>5.1f}x "
              f"{chk * 1e3:>9.1f} ms {chk / base:>5.1f}x {rep * 1e3:>9.1f} ms {rep / base:>5.1f}x {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
