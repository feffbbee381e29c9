"""Validation-curve figures from a run's metrics.csv (matplotlib imported lazily)."""
from __future__ import annotations

import csv
from pathlib import Path


def cpu_hours(rows: list[dict]) -> list[float]:
    """Cumulative CPU-hours at each row of a metrics log: the sum of the rows' ``cpu_s`` (the trainer
    process's CPU time per segment, validation included; a resumed run keeps adding to it). Rows
    without it count their wall ``time_s``, which is the CPU time of a one-thread run on a free core."""
    total, out = 0.0, []
    for r in rows:
        v = r.get("cpu_s") or r.get("time_s") or 0.0
        total += float(v)
        out.append(total / 3600.0)
    return out


def chained_runs(runs: list[list[dict]]) -> list[tuple[list[float], list[float]]]:
    """The (steps, CPU-hours) of each run of a chain, each run fine-tuned from the one before it,
    so that its axes start where that run ended: (rows of run i) -> (steps + the steps before,
    :func:`cpu_hours` + the CPU-hours before)."""
    out, s0, h0 = [], 0.0, 0.0
    for rows in runs:
        steps = [s0 + float(r["step"]) for r in rows]
        hours = [h0 + h for h in cpu_hours(rows)]
        out.append((steps, hours))
        if rows:
            s0, h0 = steps[-1], hours[-1]
    return out


def plot_curves(metrics_csv: "str | Path | list[str | Path]", out_png: str | Path, metrics: list[str], title: str = "",
                train_key: str = "train_loss", x: str = "step", labels: list[str] | None = None) -> Path:
    """Plot ``train_key`` and the given validation ``metrics`` against the training step
    (``x="step"``) or the CPU-hours spent (``x="cpu_hours"``, :func:`cpu_hours`).

    ``metrics_csv`` is one run's metrics.csv or a list of them: a chain of runs, each fine-tuned
    from the one before (:func:`chained_runs`), drawn one colour each (``labels``: their names).
    One panel per metric (the training loss first); writes ``out_png`` atomically.
    """
    import os
    import tempfile

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if x not in ("step", "cpu_hours"):
        raise ValueError(f"x must be step or cpu_hours, not {x!r}")
    paths = [metrics_csv] if isinstance(metrics_csv, (str, Path)) else list(metrics_csv)
    if labels is not None and len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} runs")
    runs = []
    for path in paths:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        if not rows:
            raise ValueError(f"{path}: no rows")
        runs.append(rows)
    axes_x = [steps if x == "step" else hours for steps, hours in chained_runs(runs)]
    keys = [train_key] + list(metrics)
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4), squeeze=False)
    for ax, k in zip(axes[0], keys):
        for i, (rows, xs) in enumerate(zip(runs, axes_x)):
            ys = [float(r[k]) for r in rows]
            ax.plot(xs, ys, marker="o", ms=3, label=None if labels is None else labels[i])
        ax.set_xlabel("step" if x == "step" else "CPU-hours")
        ax.set_title(k)
        ax.grid(alpha=0.3)
        ax.annotate(f"{ys[-1]:.4g}", (xs[-1], ys[-1]), textcoords="offset points", xytext=(-10, 8), fontsize=8)
    if labels is not None:
        axes[0][0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=out_png.parent)
    os.close(fd)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.chmod(tmp, 0o644)
    os.replace(tmp, out_png)
    return out_png
