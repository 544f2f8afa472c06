"""Where independent pieces of work run: in this process, or as Ray tasks on this machine or a cluster.

A caller hands an executor a module-level function and a list of items and gets one result per
item, in order, with ``on_result`` called as each finishes. ``LocalExecutor`` calls the function
here, one item after another. ``RayExecutor`` runs each item as a Ray task: on a Ray it starts on
this machine with ``workers`` processes, or on an existing cluster (``address``). A task whose
worker process or node dies is retried once (Ray's ``max_retries``); if it dies again, or raises,
that item's result is a ``TaskFailure`` and every other item keeps its own. Read-only inputs that
many items need (a policy) go through ``share``: into Ray's object store once, fetched once per
worker process.

Before the first task, every node of the cluster that has CPUs is asked to import milo and to
fingerprint its source; a node without the project, or another machine's node with different
code, is a ``ScaleError`` naming it (different code would break the promise that results do not
depend on the executor). Nodes on this machine that import milo from this checkout run its files.

Workers run single-threaded (OpenMP, MKL, numba): parallelism comes from tasks, and two workers of
two threads each on a 2-core machine would fight over the cores.
"""

from __future__ import annotations

import argparse
import logging
import socket
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import ModuleType, TracebackType
from typing import Any, Generic, Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = 'pip install -e ".[scale]"'
"""How to get Ray: the project's optional ``scale`` extra."""

WORKER_ENV: dict[str, str] = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
"""Environment of every task's worker process: one thread per library (torch reads OpenMP's)."""


class ScaleError(RuntimeError):
    """Ray is missing, a cluster cannot be reached or a worker cannot run the project (one line)."""


@dataclass(frozen=True)
class TaskFailure:
    """The result of an item whose task raised, or whose worker died on every attempt."""

    error: str
    """Exception type and message, one line."""


class Shared(Protocol[T]):
    """A read-only value handed to many items; ``get`` returns it wherever the item runs."""

    def get(self) -> T: ...


class Executor(Protocol):
    """What evaluation and sweeps run their items on."""

    def share(self, value: T) -> Shared[T]:
        """Wrap ``value`` for items to carry (sent to each worker once)."""

    def map(self, fn: Callable[[Any], R], items: Sequence[Any],
            on_result: Callable[[int, R | TaskFailure], object] | None = None) -> list[R | TaskFailure]:
        """``fn(item)`` for every item, results in item order; ``on_result(index, result)`` as each ends."""

    def describe(self) -> dict[str, Any]:
        """What ran the items, for result files: ``executor``, ``workers``, ``ray_address``."""


@dataclass(frozen=True)
class _LocalShared(Generic[T]):
    value: T

    def get(self) -> T:
        return self.value


class LocalExecutor:
    """Everything in this process, one item after another (an exception in ``fn`` propagates)."""

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def share(self, value: T) -> Shared[T]:
        return _LocalShared(value)

    def map(self, fn: Callable[[Any], R], items: Sequence[Any],
            on_result: Callable[[int, R | TaskFailure], object] | None = None) -> list[R | TaskFailure]:
        results: list[R | TaskFailure] = []
        for i, item in enumerate(items):
            results.append(fn(item))
            if on_result is not None:
                on_result(i, results[-1])
        return results

    def describe(self) -> dict[str, Any]:
        return {"executor": "process", "workers": 1, "ray_address": None}


_SHARED_CACHE: dict[str, Any] = {}
"""Per worker process: shared values already fetched, by object id."""


class _RayShared(Generic[T]):
    """A value in Ray's object store; the reference sits in a list so that Ray passes it to tasks
    as a reference (fetched once per process by ``get``) instead of resolving it per task."""

    def __init__(self, ref: Any) -> None:
        self._refs = [ref]

    def get(self) -> T:
        import ray

        key = self._refs[0].hex()
        if key not in _SHARED_CACHE:
            _SHARED_CACHE[key] = ray.get(self._refs[0])
        return _SHARED_CACHE[key]


def _call(fn: Callable[[Any], R], item: Any) -> R:
    """The body of every task: the caller's function (pickled by reference, so the worker imports
    it from its own milo) on one item."""
    return fn(item)


def _make_probe() -> Callable[[], dict[str, str]]:
    """A function that imports milo and fingerprints its source (the same code runs on the driver and
    on each node), or says why it cannot. Built here, so that Ray ships it by value instead of as a
    reference to this module, which a worker without milo could not import."""

    def probe() -> dict[str, str]:
        import hashlib
        import platform
        from pathlib import Path

        try:
            import milo
        except ImportError as e:
            return {"host": platform.node(), "error": f"cannot import milo ({e})"}
        root = Path(milo.__file__).parent
        digest = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
        return {"host": platform.node(), "path": str(root), "fingerprint": digest.hexdigest()[:12]}

    return probe


def import_ray(flag: str = "--workers") -> ModuleType:
    """Ray, or a ``ScaleError`` saying which extra installs it."""
    try:
        import ray
    except ImportError:
        raise ScaleError(f"{flag} needs Ray, which is not installed: {INSTALL_HINT} (the [scale] extra)") from None
    return ray


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of ``HOST:PORT`` or ``ray://HOST:PORT``; None for ``auto``."""
    if address == "auto":
        return None
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ScaleError(f"--ray-address {address!r}: expected HOST:PORT of the cluster's head "
                         "(ray start --head prints it), ray://HOST:PORT or auto")
    return host.strip("[]"), int(port)


@dataclass(frozen=True, kw_only=True)
class RayConfig:
    """How ``RayExecutor`` finds its Ray."""

    workers: int | None = None
    """Without ``address``: the worker processes of the Ray started on this machine (default: its
    cores). With ``address``: the most tasks in flight at once (default: the cluster's CPUs)."""
    address: str | None = None
    """None: start Ray on this machine (no dashboard, token authentication); else an existing cluster's head
    (``HOST:PORT``, ``ray://HOST:PORT`` for Ray Client, or ``auto``)."""
    max_retries: int = 1
    """Re-runs of a task whose worker process or node died (not of one that raised)."""
    connect_timeout_s: float = 5.0
    """How long the cluster's head port may take to answer before the address is unreachable."""
    probe_timeout_s: float = 120.0
    """How long the nodes may take to start a worker and import milo."""
    runtime_env: dict[str, Any] = field(default_factory=dict)
    """Extra Ray runtime environment of every task (merged with ``WORKER_ENV``'s variables)."""


class RayExecutor:
    """Items as Ray tasks (one CPU each); a context manager that connects, checks the nodes, and
    shuts down a Ray it started."""

    def __init__(self, config: RayConfig | None = None) -> None:
        self.config = config or RayConfig()
        self._ray: ModuleType | None = None
        self._started = False
        self._remote: Any = None
        self.workers = 0
        self.nodes = 0

    def __enter__(self) -> RayExecutor:
        flag = "--ray-address" if self.config.address else "--workers"
        ray = self._ray = import_ray(flag)
        try:
            self._connect(ray)
            env = dict(self.config.runtime_env)
            env["env_vars"] = {**WORKER_ENV, **env.get("env_vars", {})}
            self._remote = ray.remote(_call).options(num_cpus=1, max_retries=self.config.max_retries,
                                                     retry_exceptions=False, runtime_env=env)
            self._check_nodes(ray, env)
        except BaseException:
            self.__exit__(*sys.exc_info())
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None = None, exc: BaseException | None = None,
                 tb: TracebackType | None = None) -> None:
        if self._started and self._ray is not None:
            self._ray.shutdown()
            self._started = False

    def _connect(self, ray: ModuleType) -> None:
        cfg = self.config
        hp = _host_port(cfg.address) if cfg.address else None
        if hp is not None:
            try:
                socket.create_connection(hp, timeout=cfg.connect_timeout_s).close()
            except OSError as e:
                raise ScaleError(f"cannot reach the Ray cluster at {cfg.address}: {e.strerror or e} (is "
                                 "`ray start --head` running there, with its port open to this machine?)") from None
        if ray.is_initialized():  # a session the caller opened (tests, notebooks): use it as it is
            pass
        elif cfg.address is None:
            # no dashboard or job server, Ray's HTTP entry points; its gRPC ports listen on every
            # interface and take only requests with its token (~/.ray/auth_token, Ray >= 2.61)
            # address="local": a new Ray of its own, never one `ray start` left running on this machine
            ray.init(address="local", num_cpus=cfg.workers, include_dashboard=False, logging_level=logging.WARNING,
                     runtime_env={"env_vars": WORKER_ENV})
            self._started = True
        else:
            try:
                ray.init(address=cfg.address, logging_level=logging.WARNING, runtime_env={"env_vars": WORKER_ENV})
            except Exception as e:  # Ray raises ConnectionError, RuntimeError, ValueError by version and cause
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise ScaleError(f"cannot connect to the Ray cluster at {cfg.address}: {first}") from None
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            raise ScaleError(f"the Ray cluster at {cfg.address or 'this machine'} has no CPUs for tasks")
        self.workers = min(cfg.workers, cpus) if cfg.workers and cfg.address else (cfg.workers or cpus)

    def _check_nodes(self, ray: ModuleType, env: dict[str, Any]) -> None:
        """Every node with CPUs imports milo and has this driver's code, or a ``ScaleError``."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        probe = _make_probe()
        mine = probe()
        remote = ray.remote(probe)
        nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]
        self.nodes = len(nodes)
        refs = {n["NodeManagerAddress"]: remote.options(
            num_cpus=0, runtime_env=env, scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False),
        ).remote() for n in nodes}
        for ip, ref in refs.items():
            try:
                got = ray.get(ref, timeout=self.config.probe_timeout_s)
            except ray.exceptions.GetTimeoutError:
                raise ScaleError(f"Ray node {ip} did not start a worker within {self.config.probe_timeout_s:g} s")\
                    from None
            except ray.exceptions.RayError as e:
                raise ScaleError(f"Ray node {ip} cannot run a milo task: {_one_line(e)}") from None
            if "error" in got:
                raise ScaleError(f"Ray node {ip} ({got['host']}) {got['error']}: install the project on every node "
                                 f"({INSTALL_HINT} in the same checkout as this machine's)")
            same_files = (got["host"], got["path"]) == (mine["host"], mine["path"])  # a node on this machine
            if not same_files and got["fingerprint"] != mine["fingerprint"]:
                raise ScaleError(f"Ray node {ip} ({got['host']}) runs other milo code than this machine "
                                 f"({got['path']}, source {got['fingerprint']}, here {mine['fingerprint']}): install "
                                 "the same commit on every node")

    def share(self, value: T) -> Shared[T]:
        assert self._ray is not None, "use RayExecutor as a context manager"
        return _RayShared(self._ray.put(value))

    def map(self, fn: Callable[[Any], R], items: Sequence[Any],
            on_result: Callable[[int, R | TaskFailure], object] | None = None) -> list[R | TaskFailure]:
        ray = self._ray
        assert ray is not None, "use RayExecutor as a context manager"
        results: list[R | TaskFailure | None] = [None] * len(items)
        pending: dict[Any, int] = {}
        queued = iter(range(len(items)))
        for i in queued:
            pending[self._remote.remote(fn, items[i])] = i
            if len(pending) >= self.workers:
                break
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    results[i] = ray.get(ref)
                except ray.exceptions.RayError as e:  # raised in the task, or its worker died on every attempt
                    results[i] = TaskFailure(_one_line(e))
                if on_result is not None:
                    on_result(i, results[i])  # type: ignore[arg-type]
                nxt = next(queued, None)
                if nxt is not None:
                    pending[self._remote.remote(fn, items[nxt])] = nxt
        return results  # type: ignore[return-value]

    def describe(self) -> dict[str, Any]:
        return {"executor": "ray", "workers": self.workers, "ray_address": self.config.address,
                "ray_nodes": self.nodes}


def _one_line(error: BaseException) -> str:
    """``Type: message`` of a Ray error, of the exception a task raised rather than Ray's wrapper."""
    cause = getattr(error, "cause", None)
    inner = cause if isinstance(cause, BaseException) else error
    text = str(inner).strip().splitlines()
    return f"{type(inner).__name__}: {text[0] if text else ''}".strip().rstrip(":")


def _workers(text: str) -> int:
    """An argparse type: a whole number of workers >= 1."""
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers >= 1, got {text!r}")
    return int(text)


def add_flags(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers N`` and ``--ray-address ADDR`` on ``parser``; ``what`` names the tasks."""
    group = parser.add_argument_group("scale out on Ray (the [scale] extra; docs/scale.md)")
    group.add_argument("--workers", type=_workers, default=None, metavar="N",
                       help=f"run the {what} as Ray tasks on N worker processes of this machine (with "
                            "--ray-address: at most N tasks at once); results do not depend on N")
    group.add_argument("--ray-address", default=None, metavar="ADDR",
                       help="run them on an existing Ray cluster: HOST:PORT of its head (ray start --head), "
                            "ray://HOST:PORT or auto")


def make_executor(workers: int | None, address: str | None) -> LocalExecutor | RayExecutor:
    """The executor the ``--workers`` / ``--ray-address`` flags ask for: neither, this process."""
    if workers is None and address is None:
        return LocalExecutor()
    return RayExecutor(RayConfig(workers=workers, address=address))
