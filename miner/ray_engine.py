"""Mining on a Ray cluster: each device is owned by a Ray actor; the driver is the one writer.

``m2 mine --ray auto|ADDRESS`` (or ``engine = "ray"`` with ``ray = "ADDRESS"`` in the
config) runs the pool of :mod:`miner.pool` with one :class:`DeviceActor` per device.  An
actor builds its own environment and agents, and searches a tree with the session's own
loop (``MiningSession.search``); each committed-to-be iteration leaves the actor as one
batch (with the blobs it wrote) through a streaming call, and the driver writes the blobs,
then appends the batch in its own transaction with the tree's expected version.  The
driver's thread for the actor is the pool's device thread: the queue, health checks,
quarantine and ``tree_assigned`` / ``device_quarantined`` events are the pool's.

An actor that dies (killed, its node gone) ends its stream with an error: the batch in
flight never reached the driver, so nothing of it is in the log; the device is
quarantined and its tree goes back to the queue, to be folded from the log by another
actor.  Blobs are read by actors from the store's blob directory (the same machine, or a
shared file system); new blobs travel with the batches.
"""

from __future__ import annotations

import queue
import socket
import threading
from dataclasses import dataclass, field
from typing import Any, Sequence

from environments.devices import DeviceSpec, healthy
from m2core.environment import Task
from m2core.errors import PoolError
from m2store import Store
from m2store import events as store_events
from m2store.blobs import BlobStore, sha256
from m2store.reducer import TreeState, fold
from m2store.store import AppendResult, new_tree_id
from m2store.writer import Writer, WriterProcess
from miner import config as mconfig
from miner.pool import Device, DeviceLost, DevicePool, RunStopped, _suspicious, _Work
from miner.session import MiningSession, TreeResult

ACTOR_CPUS = 0.25  # an actor waits on models and devices: four share a CPU of the cluster


class RayUnreachable(PoolError):
    """The Ray cluster named by --ray cannot be reached (or ray is not installed)."""


def connect(address: str, timeout_s: float = 3.0) -> None:
    """Join the Ray cluster at ``address`` (``auto``: the one running on this machine)."""
    try:
        import ray
    except ImportError:
        raise RayUnreachable("mining on Ray needs the ray extra: pip install 'm2[ray]'") from None
    # the address is checked even in a process already on a cluster (a driver that mines twice),
    # which then stays on the cluster it joined
    if address != "auto":  # fail in seconds, not after Ray's own minute of retries
        host, colon, port = address.removeprefix("ray://").rpartition(":")
        if not colon or not port.isdigit() or not 0 < int(port) < 65536:
            raise RayUnreachable(f"the Ray address must be auto or HOST:PORT of the cluster's head "
                                 f"(e.g. --ray 127.0.0.1:6379), not {address!r}")
        try:
            with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
                pass
        except OSError as err:
            raise RayUnreachable(f"cannot reach the Ray cluster at {address} ({err}); start its head with "
                                 "`ray start --head --port 6379`, or pass --ray HOST:PORT of a running one") from None
    if ray.is_initialized():
        return
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    except (ConnectionError, RuntimeError, ValueError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise RayUnreachable(f"cannot join the Ray cluster at {address}: {first}; start one with "
                             "`ray start --head`, or pass --ray HOST:PORT") from None


class _ActorBlobs:
    """Blobs as an actor sees them: reads from the store's directory, new ones kept until
    they leave with the batch that names them."""

    def __init__(self, root: str) -> None:
        self._store = BlobStore(root, durable=False)
        self.pending: dict[str, bytes] = {}
        self._cache: dict[str, bytes] = {}

    def put(self, data: bytes) -> str:
        digest = sha256(data)
        if digest not in self._cache:
            self._cache[digest] = data
            self.pending[digest] = data
        return digest

    def get(self, digest: str) -> bytes:
        data = self._cache.get(digest)
        return data if data is not None else self._store.get(digest)

    def take(self) -> list[bytes]:
        out, self.pending = list(self.pending.values()), {}
        return out


class _Outbox:
    """The store as an actor's session sees it: an append becomes a message to the driver."""

    def __init__(self, blobs: _ActorBlobs) -> None:
        self.blobs = blobs
        self.store_seconds = 0.0
        self.out: queue.Queue = queue.Queue(maxsize=1)  # at most one batch ahead of the driver

    def append(self, stream_id: str, expected_version: int, events: Sequence[store_events.Event], *,
               run_id: str | None = None) -> AppendResult:
        self.out.put(("batch", stream_id, expected_version, list(events), self.blobs.take()))
        n = len(events)
        return AppendResult(stream_id, 0, n - 1, expected_version + n)  # seqs are the driver's


def commit_batch(writer: Writer | WriterProcess, item: tuple, run_id: str | None) -> AppendResult:
    """The driver's side of an :class:`_Outbox`: commit one ``("batch", stream, expected,
    events, blobs)`` message in its own transaction, the blobs first (an event never names a
    missing file).  A stale expected version raises the store's ConcurrencyConflict here."""
    _, stream_id, expected, batch, blobs = item
    for data in blobs:
        writer.store.blobs.put(data)
    return writer.append(stream_id, expected, batch, run_id)[0]


class _ActorSession(MiningSession):
    def commit(self, tree: TreeState, batch: Sequence[store_events.Event], run_id: str | None) -> None:
        if _suspicious(batch):
            fit, reason, checks = healthy(self.env, 3, 0.2)
            if not fit:
                raise DeviceLost(reason, checks)
        super().commit(tree, batch, run_id)


class DeviceActor:
    """One device and its agents, on the node where the device lives."""

    def __init__(self, config: dict[str, Any], environment: dict[str, Any], blob_root: str,
                 environment_info: dict[str, Any]) -> None:
        cfg = mconfig.MiningConfig.from_dict(config, where="the run's config")
        self.env = mconfig.ENVIRONMENTS[environment.get("kind", "virtual-phone")](environment, cfg.seed)
        self.outbox = _Outbox(_ActorBlobs(blob_root))
        self.session = _ActorSession(self.outbox, self.env, mconfig.build_agents(cfg, self.env), cfg.search,  # type: ignore[arg-type]
                                     seed=cfg.seed, environment_info=environment_info)

    def health(self) -> tuple[bool, str, int]:
        """(fit, last failure, checks tried) of up to 3 health checks of the actor's device."""
        return healthy(self.env, 3, 0.2)

    def mine(self, task: dict[str, Any], run_id: str, run_index: int, tree_id: str, events: list):
        """A streaming call: yields ("batch", stream, expected, events, blobs) per append, then
        ("done", TreeResult) or ("lost", reason, checks)."""
        out = self.outbox.out

        def search() -> None:
            t = Task.from_dict(task)
            try:
                if events:
                    tree = fold([store_events.RecordedEvent(*e) for e in events], tree_id)
                    result = self.session.search(tree, self.session._context(t))
                else:
                    tree, ctx = self.session.start(t, run_id=run_id, run_index=run_index, tree_id=tree_id)
                    result = self.session.search(tree, ctx)
                out.put(("done", result))
            except DeviceLost as lost:
                out.put(("lost", lost.args[0], lost.args[1]))
            except BaseException as err:  # noqa: BLE001 - reported to the driver, which stops the run
                out.put(("failed", f"{type(err).__name__}: {err}"))

        worker = threading.Thread(target=search, daemon=True)
        worker.start()
        while True:
            item = out.get()
            yield item
            if item[0] != "batch":
                return

    def close(self) -> None:
        """Close the actor's environment."""
        self.env.close()


@dataclass
class _ActorHandle:
    device: Device
    actor: Any


@dataclass
class RayDevicePool(DevicePool):
    """The pool with each device in a Ray actor (see the module's docstring)."""

    config_record: dict[str, Any] = field(default_factory=dict)  # what each actor builds its agents from

    def _build_workers(self) -> list[Any]:
        import ray

        cls = ray.remote(num_cpus=ACTOR_CPUS, max_restarts=0)(DeviceActor)
        blob_root = str(self.store.blobs.root)
        return [_ActorHandle(d, cls.options(scheduling_strategy=_placement(d.spec)).remote(
            self.config_record, d.spec.environment, blob_root,
            self.environment_info(d) if self.environment_info else {"kind": d.spec.kind})) for d in self.devices]

    def _health(self, handle: _ActorHandle) -> tuple[bool, str, int]:
        import ray

        try:
            return ray.get(handle.actor.health.remote())
        except ray.exceptions.RayError as err:
            return False, f"the actor is gone: {_first_line(err)}", 1

    def _mine(self, handle: _ActorHandle, work: _Work, run_id: str) -> TreeResult:  # type: ignore[override]
        import ray

        dev = handle.device
        if work.tree_id is None:
            work.tree_id = new_tree_id()
        self.writer.append_run(f"run:{run_id}", [store_events.TreeAssigned(tree_id=work.tree_id, run_index=work.index,
                                                                 device=dev.name)], run_id)
        events = self.writer.events(work.tree_id)
        stream = handle.actor.mine.options(num_returns="streaming").remote(
            work.task.to_dict(), run_id, work.index, work.tree_id, [tuple(e) for e in events])
        try:
            for ref in stream:
                if self.stopping.is_set():
                    raise RunStopped()
                item = ray.get(ref)
                if item[0] == "batch":
                    commit_batch(self.writer, item, run_id)
                elif item[0] == "done":
                    return item[1]
                elif item[0] == "lost":
                    raise DeviceLost(item[1], item[2])
                else:
                    raise RuntimeError(f"device {dev.name}: {item[1]}")
        except ray.exceptions.RayError as err:  # the actor died mid-tree: what it sent is committed
            raise DeviceLost(f"the actor is gone: {_first_line(err)}", 1) from None
        raise DeviceLost("the actor's stream ended without a result", 1)

    def close(self) -> None:
        """Kill every device's actor (one already dead is passed over)."""
        import ray

        for w in self._workers:
            try:
                ray.kill(w.actor)
            except Exception:  # noqa: BLE001 - already dead
                pass


def _placement(spec: DeviceSpec) -> Any:
    """Where a device's actor runs: on the node the device is attached to (``node = IP``),
    else spread over the cluster (virtual phones live anywhere)."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    if spec.node is None:
        return "SPREAD"
    for node in ray.nodes():
        if node.get("Alive") and node.get("NodeManagerAddress") == spec.node:
            return NodeAffinitySchedulingStrategy(node_id=node["NodeID"], soft=False)
    raise RayUnreachable(f"device {spec.name}: no live node {spec.node} in the Ray cluster (ray status lists them)")


def _first_line(err: BaseException) -> str:
    return (str(err).strip().splitlines() or [type(err).__name__])[0][:300]


def build_ray_pool(store: Store, cfg: Any, specs: Sequence[DeviceSpec], address: str, **kw: Any) -> RayDevicePool:
    """A pool whose devices live in actors of the Ray cluster at ``address`` (connected here)."""
    connect(address)
    devices = [Device(spec, None, None) for spec in specs]  # type: ignore[arg-type]  (they live in actors)

    def info(d: Device) -> dict[str, Any]:
        return dict(d.spec.environment, kind=d.spec.kind)

    return RayDevicePool(store, devices, cfg.search, seed=cfg.seed, environment_info=info, engine="ray",
                         config_record=cfg.to_dict(), **kw)
