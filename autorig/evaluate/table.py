"""Markdown tables: the paper's Table 1 layout with the paper's rows beside ours, and the extra metrics."""
from __future__ import annotations

import math
from typing import Mapping

#: Table 1 of Kim et al. 2021 (as printed): MPJPE and S-EMD in character heights.
PAPER_TABLE1: dict[str, dict[str, float]] = {
    "Pinocchio": {"mpjpe": 0.0913, "s_emd": 0.146, "iou": 0.509, "precision": 0.604, "recall": 0.509},
    "RigNet": {"mpjpe": 0.0889, "s_emd": 0.117, "iou": 0.601, "precision": 0.649, "recall": 0.695},
    "Kim et al. 2021": {"mpjpe": 0.0766, "s_emd": 0.0592, "iou": 0.670, "precision": 0.705, "recall": 0.694},
}

TABLE1_COLUMNS = (("mpjpe", "MPJPE ↓", "len"), ("s_emd", "S-EMD ↓", "len"), ("iou", "IoU ↑", "pct"),
                  ("precision", "Precision ↑", "pct"), ("recall", "Recall ↑", "pct"))

EXTRA_COLUMNS = (
    ("cd_j2j", "CD-J2J ↓", "len"), ("cd_j2b", "CD-J2B ↓", "len"), ("cd_b2b", "CD-B2B ↓", "len"),
    ("far_joints", "> 0.1 h ↓", "pct"), ("mirrored_joints", "mirrored ↓", "pct"),
    ("pairs_collapsed", "pairs collapsed ↓", "pct"),
    ("skin_precision", "Skin P ↑", "pct"), ("skin_recall", "Skin R ↑", "pct"), ("skin_l1", "Skin L1 ↓", "len"),
    ("skin_dist_avg", "Skin dist ↓", "len"), ("unposed_error", "Unposed ↓", "len"),
    ("repose_error", "Re-pose ↓", "len"), ("rot_err_nonleaf", "Rot non-leaf ↓", "deg"),
    ("seconds", "s / mesh", "sec"),
)


def _fmt(v, kind: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if kind == "pct":
        return f"{100 * v:.1f}%"
    if kind == "sec":
        return f"{v:.2f}"
    if kind == "deg":
        return f"{v:.1f}°"
    return f"{v:.4f}"


def markdown_table(rows: Mapping[str, Mapping[str, float]], columns, first: str = "Method") -> str:
    """A Markdown table: one row per ``rows`` key, one column per ``(key, header, kind)``."""
    head = "| " + " | ".join([first] + [c[1] for c in columns]) + " |"
    sep = "|" + "|".join(["---"] + ["---:"] * len(columns)) + "|"
    lines = [head, sep]
    for name, vals in rows.items():
        lines.append("| " + " | ".join([name] + [_fmt(vals.get(k), kind) for k, _, kind in columns]) + " |")
    return "\n".join(lines)


def table1(ours: Mapping[str, Mapping[str, float]], with_paper: bool = True) -> str:
    """Table 1: the paper's rows (marked "paper") above the methods measured here."""
    rows: dict[str, Mapping[str, float]] = {}
    if with_paper:
        for k, v in PAPER_TABLE1.items():
            rows[f"{k} (paper)"] = v
    for k, v in ours.items():
        rows[f"**{k}** (this evaluator)"] = v
    return markdown_table(rows, TABLE1_COLUMNS)


def extra_table(ours: Mapping[str, Mapping[str, float]]) -> str:
    return markdown_table(dict(ours), EXTRA_COLUMNS)


#: The per-group table's columns: Table 1's, then the rotation and skinning errors.
GROUP_COLUMNS = TABLE1_COLUMNS + (("far_joints", "> 0.1 h ↓", "pct"), ("mirrored_joints", "mirrored ↓", "pct"),
                                  ("pairs_collapsed", "pairs collapsed ↓", "pct"),
                                  ("skin_precision", "Skin P ↑", "pct"), ("skin_recall", "Skin R ↑", "pct"),
                                  ("unposed_error", "Unposed ↓", "len"),
                                  ("rot_err_nonleaf", "Rot non-leaf ↓", "deg"), ("skin_l1", "Skin L1 ↓", "len"))


def group_table(groups: Mapping[str, Mapping[str, Mapping[str, float]]],
                counts: Mapping[str, Mapping[str, int]] | None = None) -> str:
    """One row per (method, group): ``method · group (n)``."""
    rows: dict[str, Mapping[str, float]] = {}
    for method, by_group in groups.items():
        for g, vals in by_group.items():
            n = (counts or {}).get(method, {}).get(g)
            rows[f"{method} · {g}" + (f" ({n})" if n is not None else "")] = vals
    return markdown_table(rows, GROUP_COLUMNS)


def report(ours: Mapping[str, Mapping[str, float]], counts: Mapping[str, int], header: str = "",
           groups: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
           group_counts: Mapping[str, Mapping[str, int]] | None = None) -> str:
    """The whole Markdown report: Table 1, the rows per character source and input pose,
    the extra metrics, and how to read them."""
    n = ", ".join(f"{k}: {v}" for k, v in counts.items())
    parts = [
        "# Evaluation",
        header.strip(),
        "## Table 1 (Kim et al. 2021 layout)",
        "MPJPE and S-EMD in units of the ground-truth T-pose character height; IoU, precision and "
        "recall of joints within the local-shape-diameter tolerance (see `autorig/evaluate/metrics.py`). "
        "The paper's rows are copied from its Table 1 (its own test set); rows measured here are on this "
        f"dataset. Samples per method: {n}.",
        table1(ours),
        *(("## By character source and input pose",
           "The same metrics on subsets of the samples: `anny` (parametric bodies), `real` (artist-made "
           "characters), and `T-pose` (rest-like inputs: `rest:` clips and frame 0 of mocap clips, either kind). "
           "Sample counts in brackets.",
           group_table(groups, group_counts)) if groups else ()),
        "## Further metrics",
        "RigNet's Chamfer distances and skinning metrics (weights over the 22 joints; skin dist: GT skeleton "
        "and GT poses, predicted vs GT weights), the unposed-mesh error (root-aligned mean vertex distance of the "
        "T-pose meshes) and the re-pose error (GT clip applied to both rigs), all lengths in character heights.",
        extra_table(ours),
    ]
    return "\n\n".join(p for p in parts if p) + "\n"
