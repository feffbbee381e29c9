"""Work spread over Ray actors, for ``autorig rig --ray`` and ``build_dataset.py --ray``.

Ray is the optional ``ray`` extra; it is imported only inside these functions, so the
rest of autorig never needs it. One actor per worker holds what is costly to set up
(the networks, the body model) and takes items one at a time from the driver, so a
fast worker takes more of them. A worker that dies (its process killed, out of memory,
its node lost) loses the item it held: that item is handed once more to a fresh
worker, and after a second loss it is reported as lost; the batch goes on either way.
"""
from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from autorig.errors import InputError

RAY_EXTRA_HINT = "--ray needs Ray: pip install -e \".[ray]\" (or pip install \"ray>=2.10\")"


def add_ray_options(p, *, task: str, address_help: str, transfer: bool = False) -> None:
    """``--ray [ADDRESS]``, ``--ray-cpus-per-worker``, ``--ray-workers`` (and ``--ray-transfer``) on an
    argparse parser, one definition for every command that spreads work over Ray.

    Args:
        task: what the cluster does, completing "TASK on a Ray cluster" (e.g. "rig the batch").
        address_help: where to put ``--ray`` so that it does not swallow the next argument.
        transfer: whether the command can send inputs and outputs by value (``--ray-transfer``).
    """
    g = p.add_argument_group("Ray (the ray extra: pip install -e \".[ray]\")")
    g.add_argument("--ray", nargs="?", const="auto", default=None, metavar="ADDRESS",
                   help=f"{task} on a Ray cluster: HOST:PORT of its head, ray://HOST:10001, or auto (the "
                        f"default): RAY_ADDRESS, else a running local instance, else a new one. {address_help}")
    g.add_argument("--ray-cpus-per-worker", type=float, default=1.0, metavar="N",
                   help="CPUs each Ray worker reserves; also its torch threads (default: 1)")
    g.add_argument("--ray-workers", type=int, default=None, metavar="N",
                   help="Ray workers, each set up once (default: as many as the cluster's CPUs hold)")
    if transfer:
        g.add_argument("--ray-transfer", action="store_true",
                       help="send each input's bytes to the worker and the output folder back, for clusters "
                            "without shared storage")


def ray_option_error(args, *, local_option: str, swallowed: Callable[[str], bool]) -> str | None:
    """The usage error of :func:`add_ray_options`' options, or None (checked before anything is read).

    Args:
        args: the parsed namespace.
        local_option: the command's own parallelism option (``--jobs``, ``--workers``) that ``--ray``
            replaces, given when it was set; None when it was not.
        swallowed: whether ``--ray``'s value is really the next argument (an input, an override).
    """
    address = getattr(args, "ray", None)
    workers, cpus = getattr(args, "ray_workers", None), getattr(args, "ray_cpus_per_worker", 1.0)
    given = [f for f, v in (("--ray-transfer", getattr(args, "ray_transfer", False)),
                            ("--ray-workers", workers is not None), ("--ray-cpus-per-worker", cpus != 1.0)) if v]
    if address is None:
        return f"{', '.join(given)} only go{'es' if len(given) == 1 else ''} with --ray" if given else None
    if local_option:
        return f"{local_option} and --ray do not go together (--ray-workers sets the Ray workers)"
    if swallowed(address):
        return (f"--ray took {address!r} as the cluster's address; write --ray=ADDRESS or put --ray after "
                "the other arguments")
    if workers is not None and workers < 1:
        return f"--ray-workers must be at least 1, got {workers}"
    if not cpus > 0:
        return f"--ray-cpus-per-worker must be positive, got {cpus:g}"
    return None


def require_ray():
    """The ``ray`` module, or :class:`InputError` naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise InputError(RAY_EXTRA_HINT) from None
    return ray


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class Connection:
    """The driver's Ray session: ``started`` when :func:`connect` called ``ray.init``
    (and :meth:`close` ends it), not when the caller had already joined a cluster."""

    started: bool
    cpus: float

    def close(self) -> None:
        if self.started:
            import ray

            ray.shutdown()


def connect(address: str | None) -> Connection:
    """Join the Ray cluster at ``address``.

    ``None`` or ``"auto"``: the cluster named by ``RAY_ADDRESS``, else the latest one started
    on this machine, else a new local instance (Ray's own order for ``ray.init()``). Any other
    value goes to ``ray.init(address=...)``: ``HOST:PORT`` of a head node, ``ray://HOST:10001``
    for Ray Client, ``local`` for a new local instance. A driver that has already called
    ``ray.init`` (a test, a notebook) keeps its session.
    """
    import logging

    ray = require_ray()
    started = False
    if not ray.is_initialized():
        addr = None if address in (None, "", "auto") else address
        # A local instance started here runs its workers at normal priority, as --jobs does:
        # Ray's default (worker_niceness 15) makes them yield to everything else on the
        # machine. The raylet reads this when it starts; a running cluster keeps its own.
        niceness_set = "RAY_worker_niceness" not in os.environ
        if niceness_set:
            os.environ["RAY_worker_niceness"] = "0"
        try:
            # ERROR: Ray's start-up notes (a local instance, token authentication) would
            # scatter over the progress bar; the workers' own output stays in Ray's logs.
            ray.init(address=addr, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
        except Exception as e:  # noqa: BLE001 - ConnectionError, ValueError, RuntimeError, ...
            where = f"at {address}" if addr else "(RAY_ADDRESS, a running instance or a new local one)"
            raise InputError(f"cannot connect to a Ray cluster {where}: {' '.join(str(e).split()) or type(e).__name__}")
        finally:
            if niceness_set:
                os.environ.pop("RAY_worker_niceness", None)
        started = True
    cpus = float(ray.cluster_resources().get("CPU", 0.0))
    return Connection(started, cpus)


def worker_count(cpus: float, cpus_per_worker: float, requested: int | None, items: int) -> int:
    """Workers to start: ``requested``, else as many as the cluster's CPUs hold; never more
    than there are items, at least 1.

    Raises :class:`InputError` when not one worker fits the cluster (its actor would wait
    for CPUs for ever).
    """
    if cpus_per_worker <= 0:
        raise InputError(f"--ray-cpus-per-worker must be positive, got {cpus_per_worker:g}")
    if cpus < cpus_per_worker:
        raise InputError(f"the Ray cluster has {cpus:g} CPUs, fewer than one worker's "
                         f"--ray-cpus-per-worker {cpus_per_worker:g}")
    n = int(requested) if requested else int(cpus // cpus_per_worker)
    return max(1, min(n, items))


#: What a lost worker looks like to the driver: its actor died (process killed, out of
#: memory, node lost), or the result it had made lived on a node that is gone.
def _loss_errors() -> tuple[type, ...]:
    from ray.exceptions import ObjectLostError, RayActorError, WorkerCrashedError

    return (RayActorError, ObjectLostError, WorkerCrashedError)


def loss_message(e: BaseException) -> str:
    """One line for a lost worker (Ray's messages run to paragraphs)."""
    from ray.exceptions import ObjectLostError

    if isinstance(e, ObjectLostError):
        return "its result was lost with the node that held it"
    return "the worker died (process killed, out of memory or node lost)"


def run_on_actors(actor_class: type, init_args: tuple, items: list, method: str,
                  args_of: Callable[[Any], tuple], on_result: Callable[[Any, Any], None],
                  on_lost: Callable[[Any, str], None], *, workers: int, num_cpus: float,
                  on_retry: Callable[[Any, str], None] | None = None,
                  on_abandon: Callable[[Any], None] | None = None, attempts: int = 2) -> None:
    """Run ``actor.<method>(*args_of(item))`` for every item on ``workers`` actors.

    ``actor_class`` is a plain class (made a Ray actor here, ``num_cpus`` each) built with
    ``init_args``; it must have a ``ready()`` method, called once to learn that the actor is
    up before it is given an item. ``args_of`` is called when an item is handed out (so
    inputs are read one at a time, not all up front). ``on_result(item, value)`` gets each
    result on the driver, in completion order. An item whose worker is lost is handed to a
    fresh worker until it has been tried ``attempts`` times, then ``on_lost(item, reason)``;
    ``on_retry(item, reason)`` hears of each retry. An exception the method itself raises
    is ``on_lost`` at once (the methods autorig runs catch their own errors; this is a bug).

    Ctrl-C (or any exception from a callback) kills the actors, calls ``on_abandon(item)``
    for each item they held, and propagates.
    """
    import ray

    if not items:
        return
    loss = _loss_errors()
    remote = ray.remote(num_cpus=num_cpus, max_restarts=0, max_task_retries=0)(actor_class)
    queue = deque(items)
    tries: dict[int, int] = {}
    starting: dict[Any, Any] = {}  # ready() ref -> actor
    busy: dict[Any, tuple[Any, Any]] = {}  # method ref -> (actor, item)
    actors: list = []
    # Actors that die before their first item (a crash while loading) are replaced too, but
    # not for ever: a node that kills every worker at start-up would otherwise spin.
    budget = {"starts": workers + 2 * len(items)}

    def start() -> None:
        if budget["starts"] <= 0:
            return
        budget["starts"] -= 1
        a = remote.remote(*init_args)
        actors.append(a)
        starting[a.ready.remote()] = a

    def retire(a) -> None:
        try:
            ray.kill(a, no_restart=True)
        except Exception:  # noqa: BLE001 - already gone
            pass

    def hand_out(a) -> None:
        if not queue:
            retire(a)  # no more work: its CPUs go back to the cluster
            return
        item = queue.popleft()
        busy[getattr(a, method).remote(*args_of(item))] = (a, item)

    try:
        for _ in range(min(workers, len(items))):
            start()
        while busy or (queue and starting):
            refs = list(busy) + list(starting)
            (ref,), _ = ray.wait(refs, num_returns=1)
            if ref in starting:
                a = starting.pop(ref)
                try:
                    ray.get(ref)
                except loss:
                    retire(a)
                    if queue:
                        start()
                    continue
                hand_out(a)
                continue
            a, item = busy.pop(ref)
            try:
                value = ray.get(ref)
            except loss as e:
                retire(a)
                key = id(item)
                tries[key] = tries.get(key, 1) + 1
                reason = loss_message(e)
                if tries[key] <= attempts:
                    queue.appendleft(item)
                    if on_retry is not None:
                        on_retry(item, reason)
                else:
                    on_lost(item, f"{reason}, {attempts} times")
                if queue:
                    start()
                continue
            except ray.exceptions.RayTaskError as e:
                first = str(getattr(e, "cause", None) or e).strip().splitlines() or [type(e).__name__]
                on_lost(item, f"internal error in the worker: {first[-1]}")
                hand_out(a)
                continue
            on_result(item, value)
            hand_out(a)
        for item in queue:  # no worker could be started for these
            on_lost(item, "no Ray worker could be started for it")
        queue.clear()
    except BaseException:
        for a in actors:
            retire(a)
        if on_abandon is not None:
            for _, item in busy.values():
                on_abandon(item)
        raise
    for a in actors:
        retire(a)


def host_tag() -> str:
    """``host:pid`` of this process, for a worker's ``ready()``."""
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"
