"""``max_concurrency`` over a whole Ray cluster: one slots actor per model server.

In one process a :class:`threading.BoundedSemaphore` per server bounds the requests in flight
(:func:`m2agents.openai_backend.server_slots`).  On Ray every device is an actor, a
process of its own, so a per-process bound would let the cluster send ``actors x limit``
requests to one server.  When the OpenAI-compatible backend runs inside a Ray actor it takes
its slot from :class:`ServerSlots` instead: one named, detached actor per (base URL, limit)
in the ``m2`` namespace, found or created by the first actor that asks, shared by every
actor of every job on the cluster.

Leases, not counts
    A slot is a *lease* that expires ``lease_s`` (:data:`LEASE_S`, 30 s) after it was taken
    or last renewed.  The holder releases it when its request ends (in ``finally``), and a
    renewer thread in each process renews the leases it holds every ``lease_s / 3``.  An
    actor killed mid-request (``ray.kill``, SIGKILL, its node gone) runs no ``finally`` and
    renews nothing: its slots come back at most ``lease_s`` later, never lost for good.  A
    request longer than the lease keeps its slot, because it is renewed.  An acquire still
    waiting when its caller dies is granted, never renewed, and expires the same way.

Lifetime
    Detached, so that it outlives the actor that created it (another actor may still hold
    slots); it ends itself after :data:`IDLE_EXIT_S` without leases or calls, and the next
    actor that needs it creates it again (a handle to an ended one is replaced on the next
    call).  Should the slots actor itself be lost (its node gone), the new one starts empty:
    the requests then in flight are not counted, so until they end the server may see up to
    twice the limit; the bound holds again from then on.
"""

from __future__ import annotations

import asyncio
import hashlib
import sys
import threading
import time
import uuid
from typing import Any

NAMESPACE = "m2"
LEASE_S = 30.0  # a slot whose holder stopped renewing comes back after this long
IDLE_EXIT_S = 600.0  # a slots actor without leases or calls for this long ends itself


def in_ray_actor() -> bool:
    """Is this process a Ray actor?  (Ray is only imported where it already is.)"""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return False
    return ray.get_runtime_context().get_actor_id() is not None


def actor_name(base_url: str, limit: int) -> str:
    """The Ray actor's name for a server URL and a limit (one actor per pair, in every process)."""
    url = base_url.rstrip("/")
    return f"m2-slots-{hashlib.sha256(url.encode()).hexdigest()[:16]}-{limit}"


class ServerSlots:
    """The slots of one model server (an async Ray actor; see the module docstring)."""

    def __init__(self, base_url: str, limit: int, idle_exit_s: float = IDLE_EXIT_S) -> None:
        self.base_url = base_url
        self.limit = limit
        self.idle_exit_s = idle_exit_s
        self.leases: dict[str, float] = {}  # lease id -> when it expires (monotonic)
        self.granted = 0
        self.expired = 0
        self.max_held = 0
        self._last_call = time.monotonic()
        self._cond: asyncio.Condition | None = None

    def _condition(self) -> asyncio.Condition:
        if self._cond is None:  # made in the actor's event loop, on the first call
            self._cond = asyncio.Condition()
            asyncio.get_running_loop().create_task(self._sweep())
        return self._cond

    def _expire(self) -> None:
        now = time.monotonic()
        for lease, until in list(self.leases.items()):
            if until <= now:
                del self.leases[lease]
                self.expired += 1

    async def acquire(self, lease_s: float) -> str:
        """Wait for a free slot; the id of the lease that holds it."""
        cond = self._condition()
        async with cond:
            while True:
                self._last_call = time.monotonic()
                self._expire()
                if len(self.leases) < self.limit:
                    break
                wait = min(self.leases.values()) - time.monotonic()
                try:  # woken by a release, or when the first lease would expire
                    await asyncio.wait_for(cond.wait(), timeout=max(0.01, min(wait, 1.0)))
                except asyncio.TimeoutError:
                    pass
            lease = uuid.uuid4().hex
            self.leases[lease] = time.monotonic() + lease_s
            self.granted += 1
            self.max_held = max(self.max_held, len(self.leases))
            return lease

    async def release(self, lease: str) -> None:
        """Give back ``lease`` (unknown or expired leases are ignored) and wake one waiter."""
        cond = self._condition()
        async with cond:
            self._last_call = time.monotonic()
            if self.leases.pop(lease, None) is not None:
                cond.notify()

    async def renew(self, leases: list[str], lease_s: float) -> list[str]:
        """Extend these leases; the ones no longer held (expired) are returned."""
        self._last_call = now = time.monotonic()
        lost = []
        for lease in leases:
            if lease in self.leases:
                self.leases[lease] = now + lease_s
            else:
                lost.append(lease)
        return lost

    async def stats(self) -> dict[str, Any]:
        """The slots' counters after expiring stale leases: held, granted, expired, the most held."""
        self._expire()
        return {"base_url": self.base_url, "limit": self.limit, "held": len(self.leases), "granted": self.granted,
                "expired": self.expired, "max_held": self.max_held}

    async def _sweep(self) -> None:
        import ray

        while True:
            await asyncio.sleep(1.0)
            async with self._condition():
                before = len(self.leases)
                self._expire()
                if len(self.leases) < before:
                    self._condition().notify(before - len(self.leases))
                idle = not self.leases and time.monotonic() - self._last_call > self.idle_exit_s
            if idle:
                ray.actor.exit_actor()


class ClusterSlots:
    """The client side, one per (server, limit) in a process: ``with slots: request()``."""

    def __init__(self, base_url: str, limit: int) -> None:
        self.base_url = base_url.rstrip("/")
        self.limit = limit
        self.name = actor_name(base_url, limit)
        self._handle: Any = None
        self._lock = threading.Lock()
        self._held = threading.local()  # this thread's leases, innermost last

    def handle(self) -> Any:
        """The Ray actor holding this server's slots, created (detached) or found on first use."""
        import ray

        with self._lock:
            if self._handle is None:
                cls = ray.remote(num_cpus=0, max_restarts=0, max_concurrency=1000)(ServerSlots)
                self._handle = cls.options(name=self.name, namespace=NAMESPACE, lifetime="detached",
                                           get_if_exists=True).remote(self.base_url, self.limit, IDLE_EXIT_S)
            return self._handle

    def _call(self, method: str, *args: Any) -> Any:
        """A call on the slots actor; one that has ended (idle, killed) is found or made again."""
        import ray

        for attempt in range(3):
            h = self.handle()
            try:
                return ray.get(getattr(h, method).remote(*args))
            except ray.exceptions.RayActorError:
                with self._lock:
                    if self._handle is h:
                        self._handle = None
                if attempt == 2:
                    raise
                time.sleep(0.2)

    def __enter__(self) -> "ClusterSlots":
        lease_s = LEASE_S
        lease = self._call("acquire", lease_s)
        stack = getattr(self._held, "stack", None)
        if stack is None:
            stack = self._held.stack = []
        stack.append(lease)
        _RENEWER.hold(self, lease, lease_s)
        return self

    def __exit__(self, *exc: Any) -> None:
        lease = self._held.stack.pop()
        _RENEWER.drop(lease)
        try:
            self.handle().release.remote(lease)  # no need to wait: the slot is free once it arrives
        except Exception:  # noqa: BLE001 - an ended actor: the lease went with it
            pass


class _Renewer:
    """One thread per process renewing the leases its requests hold."""

    def __init__(self) -> None:
        self._leases: dict[str, tuple[ClusterSlots, float]] = {}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def hold(self, slots: ClusterSlots, lease: str, lease_s: float) -> None:
        with self._lock:
            self._leases[lease] = (slots, lease_s)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="m2-slot-renewer", daemon=True)
                self._thread.start()

    def drop(self, lease: str) -> None:
        with self._lock:
            self._leases.pop(lease, None)

    def _run(self) -> None:
        while True:
            with self._lock:
                held = dict(self._leases)
            period = min([s for _, s in held.values()] or [LEASE_S]) / 3
            by_actor: dict[int, tuple[ClusterSlots, float, list[str]]] = {}
            for lease, (slots, lease_s) in held.items():
                by_actor.setdefault(id(slots), (slots, lease_s, []))[2].append(lease)
            for slots, lease_s, leases in by_actor.values():
                try:
                    slots.handle().renew.remote(leases, lease_s)
                except Exception:  # noqa: BLE001 - an ended actor: its leases are gone anyway
                    pass
            time.sleep(period)


_RENEWER = _Renewer()
_CLUSTER: dict[tuple[str, int], ClusterSlots] = {}
_CLUSTER_LOCK = threading.Lock()


def cluster_slots(base_url: str, limit: int) -> ClusterSlots:
    """The cluster-wide slots of a server, shared by every agent of this process."""
    key = (base_url.rstrip("/"), limit)
    with _CLUSTER_LOCK:
        slots = _CLUSTER.get(key)
        if slots is None:
            slots = _CLUSTER[key] = ClusterSlots(base_url, limit)
        return slots


__all__ = ["IDLE_EXIT_S", "LEASE_S", "NAMESPACE", "ClusterSlots", "ServerSlots", "actor_name", "cluster_slots",
           "in_ray_actor"]
