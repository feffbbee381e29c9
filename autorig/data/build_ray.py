"""``scripts/build_dataset.py --ray [ADDRESS]``: the dataset builder's characters on Ray.

Everything but the workers is :func:`autorig.data.build.build_dataset`'s: the plan, the
seeds (each character's from ``(seed, index)``, so where it is built does not matter),
resuming, the manifest and its content hash. Each Ray worker is an actor that prepares
the body model and pose sources once (:func:`autorig.data.build._init_worker`) and builds
one character at a time (:func:`autorig.data.build._run_task`), writing its shard into the
output folder itself: that folder, the config's character roots and BVH roots must be on
storage every node sees at the same path. A worker lost mid-character has the character
rebuilt once on a fresh worker; a second loss is a failure in the manifest.
"""
from __future__ import annotations

import sys


class BuildWorker:
    """One Ray actor: the builder's per-process state, then one character per call."""

    def __init__(self, cfg: dict):
        from autorig.data.build import _init_worker

        _init_worker(cfg)

    def ready(self) -> str:
        from autorig.ray_pool import host_tag

        return host_tag()

    def build(self, task, out: str) -> dict:
        from autorig.data.build import _run_task

        return _run_task((task, out))


def ray_executor(address: str | None, cpus_per_worker: float = 1.0, workers: int | None = None):
    """An ``executor`` for :func:`~autorig.data.build.build_dataset` that builds on Ray."""

    def executor(cfg: dict, args: list, on_result) -> int:
        from autorig.ray_pool import connect, run_on_actors, worker_count

        conn = connect(address)
        try:
            n = worker_count(conn.cpus, cpus_per_worker, workers, len(args))

            def lost(a, reason: str) -> None:
                t = a[0]
                on_result({"id": t.id, "index": t.index, "split": t.split, "kind": t.kind,
                           "source_kind": t.source_kind, "error": f"RayWorkerLost: {reason}"})

            def retry(a, reason: str) -> None:
                from tqdm import tqdm

                tqdm.write(f"build: {a[0].id}: {reason}; building it once more on another worker", file=sys.stderr)

            run_on_actors(BuildWorker, (cfg,), list(args), "build", lambda a: a, lambda a, r: on_result(r), lost,
                          workers=n, num_cpus=cpus_per_worker, on_retry=retry)
        finally:
            conn.close()
        return n

    return executor
