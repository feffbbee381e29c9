"""Per-epoch metrics to CSV (always) and TensorBoard (when importable)."""
from __future__ import annotations

import csv
import os
from pathlib import Path


class MetricLogger:
    """Append rows of scalars to ``metrics.csv``; mirror them to TensorBoard.

    The CSV header is fixed by the first row written (or read back from an existing
    file on resume). A later row with new keys (a run resumed from before the per-kind
    ``val/<kind>/*`` columns) rewrites the file under the extended header, earlier rows
    blank in the new columns, so no column ever shifts.
    """

    def __init__(self, out_dir: str | Path, enabled: bool = True, tensorboard: bool = True, resume: bool = False):
        self.enabled = enabled
        self.path = Path(out_dir) / "metrics.csv"
        self.fields: list[str] | None = None
        self.tb = None
        if not enabled:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume and self.path.is_file():
            with open(self.path, newline="") as f:
                header = next(csv.reader(f), None)
            self.fields = header
        elif self.path.exists():
            self.path.unlink()
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.tb = SummaryWriter(log_dir=str(Path(out_dir) / "tb"))
            except Exception:  # tensorboard not installed: CSV only
                self.tb = None

    def log(self, row: dict, step: int) -> None:
        if not self.enabled:
            return
        row = {k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v) for k, v in row.items()}
        if self.fields is None:
            self.fields = list(row.keys())
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(self.fields)
        extra = [k for k in row if k not in self.fields]
        if extra:
            with open(self.path, newline="") as f:
                old = list(csv.DictReader(f))
            self.fields = self.fields + extra
            tmp = self.path.with_name(self.path.name + ".tmp")
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.fields)
                w.writeheader()
                w.writerows(old)
            os.replace(tmp, self.path)
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields).writerow(row)
            f.flush()
            os.fsync(f.fileno())
        if self.tb is not None:
            for k, v in row.items():
                if isinstance(v, float):
                    self.tb.add_scalar(k, v, step)
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
