"""A Ray actor for tests/test_ray.py that dies on purpose (Ray workers import it by name,
so it lives in a module of its own on the workers' PYTHONPATH)."""
from __future__ import annotations

import os
from pathlib import Path


class Flaky:
    """``run("die-once:K")`` kills its own process the first time K is seen (a marker file
    under ``folder`` remembers it across workers), ``run("die-always:K")`` every time; any
    other item comes back upper-cased."""

    def __init__(self, folder: str):
        self.folder = Path(folder)

    def ready(self) -> int:
        return os.getpid()

    def run(self, item: str) -> str:
        if item.startswith("die-always"):
            os._exit(1)
        if item.startswith("die-once"):
            marker = self.folder / item.replace(":", "_")
            if not marker.exists():
                marker.write_text(str(os.getpid()))
                os._exit(1)
        return item.upper()
