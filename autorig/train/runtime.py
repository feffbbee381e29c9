"""Process-level training plumbing: seeding, device choice, DDP, mixed precision.

``torchrun --nproc_per_node N`` sets RANK / WORLD_SIZE / LOCAL_RANK; when they are
present (and WORLD_SIZE > 1) :func:`setup_runtime` joins the process group with
``nccl`` on CUDA and ``gloo`` on CPU. Single-process runs need nothing.
"""
from __future__ import annotations

import contextlib
import os
import random
import sys
from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Runtime:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    distributed: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def cuda(self) -> bool:
        return self.device.type == "cuda"


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)
    if torch.cuda.is_available():
        torch.cuda.manual_seed_all(seed)


def select_device(pref: str = "auto", local_rank: int = 0) -> torch.device:
    """``auto`` picks CUDA when available; ``cpu`` / ``cuda`` / ``cuda:N`` force one."""
    if pref in (None, "auto"):
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(pref)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            from autorig.errors import InputError

            raise InputError("device=cuda requested but CUDA is not available")
        if dev.index is None:
            dev = torch.device(f"cuda:{local_rank}")
    return dev


def setup_runtime(device: str = "auto") -> Runtime:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = select_device(device, local)
    if world > 1:
        import torch.distributed as dist

        backend = "nccl" if dev.type == "cuda" else "gloo"
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        if not dist.is_initialized():
            dist.init_process_group(backend=backend)
        return Runtime(rank, world, local, dev, True)
    return Runtime(0, 1, 0, dev, False)


def cleanup_runtime(rt: Runtime) -> None:
    """The end of a trainer's run. In a torchrun worker the process ends here, with exit status 0,
    once every rank has reached this point: tearing down the gloo process group and its worker
    threads at exit aborted a worker once in CI ("terminate called without an active exception",
    SIGABRT after the run's checkpoints were written), so nothing is torn down; the operating system
    reclaims the group. A run in one process returns."""
    if rt.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.barrier()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


def wrap_ddp(model: torch.nn.Module, rt: Runtime, sync_bn: bool = False) -> torch.nn.Module:
    """DDP wrapper when distributed (SyncBatchNorm only on CUDA, where it is supported)."""
    if not rt.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel as DDP

    if sync_bn and rt.cuda:
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    return DDP(model, device_ids=[rt.device.index] if rt.cuda else None)


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return model.module if hasattr(model, "module") else model


def autocast(rt: Runtime, enabled: bool):
    """bf16/fp16 autocast on CUDA when enabled; a no-op context on CPU (exact fp32 there)."""
    if enabled and rt.cuda:
        return torch.autocast("cuda", dtype=torch.float16)
    return contextlib.nullcontext()


def grad_scaler(rt: Runtime, enabled: bool) -> torch.amp.GradScaler:
    return torch.amp.GradScaler("cuda", enabled=bool(enabled and rt.cuda))


def all_reduce_sums(values: dict[str, float], rt: Runtime) -> dict[str, float]:
    """Sum a dict of floats over ranks (for metric numerators/denominators)."""
    if not rt.distributed:
        return dict(values)
    import torch.distributed as dist

    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=rt.device)
    dist.all_reduce(t)
    return {k: float(v) for k, v in zip(keys, t.tolist())}


def broadcast_flag(flag: bool, rt: Runtime) -> bool:
    if not rt.distributed:
        return flag
    import torch.distributed as dist

    t = torch.tensor([1.0 if flag else 0.0], device=rt.device)
    dist.broadcast(t, 0)
    return bool(t.item() > 0.5)


def barrier(rt: Runtime) -> None:
    if rt.distributed:
        import torch.distributed as dist

        dist.barrier()
