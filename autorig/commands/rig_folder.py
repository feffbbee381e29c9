"""Rig one input into one output folder: the files ``autorig rig`` writes and its report.

The lower half of the rig command: :mod:`autorig.commands.rig` (one input) and
:mod:`autorig.commands.rig_batch` (many) both call :func:`rig_to_folder`; this module
imports neither. The outputs are listed in :mod:`autorig.commands.rig`.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

FORMATS = ("glb", "obj", "bvh", "npz", "rig", "png", "json", "fbx")
#: What ``--format`` defaults to: everything but FBX, which needs the optional ``fbx`` extra.
DEFAULT_FORMATS = tuple(f for f in FORMATS if f != "fbx")
FILENAMES = {"glb": "rigged.glb", "obj": "unposed.obj", "bvh": "skeleton.bvh", "npz": "weights.npz",
             "rig": "rig.txt", "png": "preview.png", "json": "report.json", "fbx": "rigged.fbx"}


def thread_count(args) -> int:
    """torch intra-op threads from ``--threads`` (default: cores - 1, at least 1).

    Measured on the 2-core development machine under load: the 8K-vertex rig took
    0.73 s with 1 thread and 2.99 s with torch's default of 2. The count is applied
    by the pipeline when it loads the networks, so bad inputs fail before torch loads.
    """
    import os

    n = getattr(args, "threads", None)
    if n is not None and n < 1:
        from autorig.errors import UsageError

        raise UsageError(f"--threads must be at least 1, got {n}")
    return int(n) if n is not None else max(1, (os.cpu_count() or 1) - 1)


def rig_to_folder(input_path, outdir, formats=DEFAULT_FORMATS, up_axis=None, device="cpu", max_vertices=8000,
                  weights=None, resolution=None, pipeline=None, title: str | None = None,
                  extra_files: dict | None = None, threads: int | None = None, given_joints=None,
                  write_dir=None, second_try: bool = True, compress: str | None = None):
    """Run the pipeline and write the chosen outputs atomically into ``outdir``.

    ``extra_files`` maps more file names to ``writer(path)`` callables written in the
    same atomic step. ``given_joints``: :class:`autorig.io.joints_file.GivenJoints` kept
    exactly. ``write_dir``: a context manager factory ``write_dir(outdir)`` yielding the
    folder to write into (default :func:`autorig.io.atomic.atomic_output_dir`).
    ``compress``: None, ``"draco"`` or ``"meshopt"`` for rigged.glb (:mod:`autorig.io.gltf_compress`).
    Returns ``(RigResult, written file names, report dict)``.
    Nothing is created at ``outdir`` unless everything succeeds.
    """
    from autorig.io.atomic import atomic_output_dir, check_output_dir
    from autorig.pipeline import Pipeline

    outdir = Path(outdir)
    # Refuse an unusable output location before spending time on the networks.
    check_output_dir(outdir)
    if "fbx" in formats:
        from autorig.io.fbx_export import require_bpy

        require_bpy()  # fails at once, with the extra to install, before anything runs
    pipe = pipeline or Pipeline(weights=weights, device=device, max_vertices=max_vertices, resolution=resolution,
                                threads=threads, second_try=second_try)
    result = pipe.run(input_path, up_axis=up_axis, given_joints=given_joints)
    with (write_dir or atomic_output_dir)(outdir) as tmp:
        written, export_t = write_outputs(result, tmp, formats, title=title, compress=compress)
        for name, writer in (extra_files or {}).items():
            writer(tmp / name)
            written.append(name)
        report = build_report(result, written, export_t, pipe, given_joints, compress=compress)
        if "json" in formats:
            (tmp / FILENAMES["json"]).write_text(json.dumps(report, indent=2))
            if FILENAMES["json"] not in written:
                written.append(FILENAMES["json"])
    return result, written, report


def write_outputs(result, folder: Path, formats=DEFAULT_FORMATS, title: str | None = None,
                  compress: str | None = None) -> tuple[list[str], dict]:
    """Write every requested output except report.json into ``folder``; returns names and seconds per file.
    ``compress`` applies to rigged.glb only."""
    written: list[str] = []
    times: dict[str, float] = {}
    writers = {"glb": lambda r, p: write_glb(r, p, compress=compress), "obj": write_obj, "bvh": write_skeleton_bvh,
               "npz": write_weights_npz, "rig": write_rig_txt, "png": lambda r, p: write_preview(r, p, title=title),
               "fbx": write_fbx}
    for f in formats:
        if f == "json":
            continue
        t0 = time.perf_counter()
        writers[f](result, folder / FILENAMES[f])
        times[FILENAMES[f]] = time.perf_counter() - t0
        written.append(FILENAMES[f])
    return written, times


def input_pose_animation(result) -> dict:
    """The ``input_pose`` clip: one keyframe of local rotations and the root translation."""
    return {"name": "input_pose", "times": np.array([0.0]), "local_rot": result.local_rot[None],
            "root_pos": result.posed_joints[None, 0]}


def write_glb(result, path: Path, compress: str | None = None) -> None:
    from autorig.io.gltf import write_rigged_glb
    from autorig.io.materials import look_normals

    # glTF's unit is the metre: a centimetre FBX's rig is scaled in its data (vertices,
    # joints, root motion), not by a root-node scale, so that every glTF reader (three.js,
    # Blender's importer, ours) gets metres with identity object transforms.
    s = getattr(result, "gltf_scale", 1.0)
    anim = input_pose_animation(result)
    anim["root_pos"] = anim["root_pos"] * s
    # The input's primitives, UVs, colours, materials and textures (result.look) are kept.
    write_rigged_glb(path, result.unposed_verts * s, result.faces, result.weights, result.bind_joints * s,
                     animations=[anim], look=getattr(result, "look", None), normals=look_normals(result),
                     compress=compress)


def write_fbx(result, path: Path) -> None:
    from autorig.io.fbx_export import write_rigged_fbx

    write_rigged_fbx(path, result)


def write_obj(result, path: Path) -> None:
    look = getattr(result, "look", None)
    if look is not None and not look.is_plain:
        from autorig.io.exchange import write_obj_with_look

        # With an .mtl and the textures beside it.
        write_obj_with_look(path, result.unposed_verts, result.faces, look,
                            "autorig unposed T-pose mesh (file units, Y up)")
        return
    write_obj_arrays(path, result.unposed_verts, result.faces, "autorig unposed T-pose mesh (file units, Y up)")


def write_obj_arrays(path: Path, verts, faces, comment: str = "") -> None:
    """Plain OBJ: ``v`` lines and 1-based ``f`` lines (full precision, no materials)."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64) + 1
    with open(path, "w") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        np.savetxt(fh, v, fmt="v %.9g %.9g %.9g")
        np.savetxt(fh, f, fmt="f %d %d %d")


def write_skeleton_bvh(result, path: Path) -> None:
    """Offsets from the bind skeleton; one frame, the input pose."""
    from autorig.io.bvh import write_bvh_22

    write_bvh_22(path, result.bind_joints, result.local_rot[None], result.posed_joints[None, 0], fps=30.0)


def write_weights_npz(result, path: Path) -> None:
    from autorig.skeleton import JOINT_NAMES, PARENTS

    with open(path, "wb") as fh:
        np.savez(fh, weights=result.weights.astype(np.float32), joint_names=np.array(JOINT_NAMES),
                 parents=np.asarray(PARENTS, dtype=np.int64), bind_joints=result.bind_joints,
                 posed_joints=result.posed_joints, global_rotations=result.global_rot,
                 local_rotations=result.local_rot, faces=result.faces.astype(np.int64))


def write_rig_txt(result, path: Path) -> None:
    from autorig.io.exchange import write_rignet_rig

    write_rignet_rig(path, result.bind_joints, result.weights)


def write_preview(result, path: Path, title: str | None = None) -> None:
    from autorig.render import render_rig_preview

    render_rig_preview(path, result.input_verts, result.faces, result.posed_joints, result.unposed_verts,
                       result.bind_joints, result.weights, title=title or Path(result.source).name)


def build_report(result, written: list[str], export_times: dict, pipe=None, given_joints=None,
                 compress: str | None = None) -> dict:
    import platform
    from dataclasses import asdict

    import autorig
    from autorig.skeleton import JOINT_NAMES

    t = dict(result.timings)
    given = set(getattr(result, "given_joints", ()) or ())
    report = {
        "autorig_version": getattr(autorig, "__version__", None) or _version(),
        "input": str(result.source),
        # absolute, for the viewer's re-rig (the folder may be viewed from anywhere)
        "input_path": str(Path(result.source).resolve()) if result.source and Path(result.source).is_file() else None,
        "mesh": asdict(result.stats),
        "output_frame": "file units, Y up (x_out = up_axis_rotation @ x_file)",
        # glTF outputs are in metres: their positions are the output frame's times gltf_scale.
        "source_unit_meters": getattr(result, "unit_meters", None),
        "gltf_scale": getattr(result, "gltf_scale", 1.0),
        # rigged.glb's geometry compression (--compress): null, "draco" or "meshopt"
        "compress": compress,
        "up_axis_rotation": np.asarray(result.normalization.rotation).tolist(),
        "normalization": result.normalization.to_dict(),
        "bind_height": result.height,
        "weights": result.weights_source,
        "device": getattr(pipe, "device", None),
        "grid_resolution": getattr(pipe, "resolution", None) if pipe is not None and pipe._models else None,
        "timings_s": {k: round(float(v), 4) for k, v in t.items()},
        "export_timings_s": {k: round(float(v), 4) for k, v in export_times.items()},
        "warnings": list(result.warnings),
        # the self-check (autorig.selfcheck): its verdict also at the top, as the viewer's editor reads it
        "verdict": None if getattr(result, "selfcheck", None) is None else
        {"verdict": result.selfcheck.verdict.verdict, "score": round(float(result.selfcheck.verdict.score), 4)},
        "selfcheck": None if getattr(result, "selfcheck", None) is None else result.selfcheck.to_dict(),
        "look": _look_summary(result),
        "joints": {n: {"posed": [round(float(x), 6) for x in result.posed_joints[i]],
                       "bind": [round(float(x), 6) for x in result.bind_joints[i]],
                       "confidence": (None if result.confidence is None else round(float(result.confidence[i]), 4)),
                       "given": n in given}
                   for i, n in enumerate(JOINT_NAMES)},
        "outputs": list(written) + (["report.json"] if "report.json" not in written else []),
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
    }
    if given:
        # which joints a person fixed, from what, and the automatic rig they corrected (the
        # viewer's reset); joints in the output frame like "joints"
        report["given_joints"] = {"names": [n for n in JOINT_NAMES if n in given],
                                  "source": getattr(given_joints, "source", None),
                                  "markers": dict(getattr(given_joints, "markers", None) or {})}
        auto = getattr(result, "automatic_joints", None)
        if auto is not None:
            report["automatic_joints"] = {n: [round(float(x), 6) for x in auto[i]] for i, n in enumerate(JOINT_NAMES)}
    return report


def _look_summary(result) -> dict:
    from autorig.io.materials import look_summary

    return look_summary(getattr(result, "look", None))


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("autorig")
    except Exception:  # noqa: BLE001 - metadata absent in a source checkout
        return "unknown"
