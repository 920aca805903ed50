"""Ray in place of the local process pool: collection shards and evaluation cells as Ray tasks.

    tenet-collect --suite mt10 --ray                  # a local Ray on the cores this process may use
    tenet-eval --checkpoint X --ray 10.0.0.5:6379     # join a running cluster (its head's address)

The process pool stays the default. Ray is an optional extra (`pip install -e '.[distributed]'`),
imported only inside these functions, so `import tenet` never loads it and a machine without it
runs everything but `--ray`. Results do not depend on the engine: each job carries its own seeds
and the callers keep the job order. Ray reruns a job whose worker died (MAX_RETRIES); jobs return
their results to the driver, which alone writes files (atomically), so a killed worker leaves
nothing half written. Every node of a cluster needs tenet installed, as the driver has it.
"""

from __future__ import annotations

import logging
import os
import socket
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence

from tenet.errors import TenetError

LOCAL = "local"  # `--ray` with no address: start a Ray on this machine
EXTRA = "pip install -e '.[distributed]'"
CLIENT_SCHEME = "ray://"  # Ray Client, for a driver outside the cluster (needs ray[client])
CONNECT_TIMEOUT_S = 3.0  # the reachability probe's; ray.init itself retries an address 20 times
MAX_RETRIES = 3  # reruns of a job whose worker process died (Ray's default, stated)
# Joining a cluster, Ray tries its head ~1 s per attempt for 20 attempts; 5 here (a user's own
# RAY_gcs_server_port_wait_time_s wins): a live head answers the first, and a port that is open but
# not Ray's (a proxy) fails in seconds.
JOIN = {"RAY_gcs_server_port_wait_time_s": "5"}
HELP = ("run the jobs as Ray tasks: with no ADDRESS on a local Ray with the cores this process may use, else on "
        "the cluster at ADDRESS (its head's HOST:PORT, from a node of it, or ray://HOST:PORT); needs " + EXTRA)


def require_ray() -> Any:
    """The ray module, or a one-line TenetError naming the extra to install."""
    try:
        import ray  # the optional extra: imported only when --ray asks for it
    except ImportError:
        raise TenetError(f"--ray needs Ray, which is not installed: {EXTRA}") from None
    return ray


def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of `HOST:PORT` or `ray://HOST:PORT` (IPv6 hosts in brackets)."""
    rest = address[len(CLIENT_SCHEME):] if address.startswith(CLIENT_SCHEME) else address
    host, sep, port = rest.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if (not sep or not host or not port.isascii() or not port.isdigit() or not 0 < int(port) < 65536
            or any(c.isspace() or c in "/?#@[]" for c in host) or "://" in rest):
        raise TenetError(f"--ray address {address!r} is malformed: expected HOST:PORT (the head node's address, "
                         f"e.g. 10.0.0.5:6379) or {CLIENT_SCHEME}HOST:PORT, or no address for a local Ray")
    return host, int(port)


def check(address: str) -> None:
    """Refuse, before any work, a --ray that cannot run: Ray missing, an address malformed or unreachable.

    The probe is a plain TCP connect with a short timeout: ray.init would retry an unreachable
    address 20 times, a second or more each, before it gives up."""
    require_ray()
    if address == LOCAL:
        return
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise TenetError(f"the Ray cluster at {address} could not be reached within {CONNECT_TIMEOUT_S:g} s "
                         f"({reason})") from None


def allowed_cpus() -> int:
    """The cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextmanager
def session(address: str) -> Iterator[Any]:
    """Ray started (LOCAL) or joined for the block; one already running in this process is reused
    and left running. Quiet: no dashboard, warnings only, workers' output not echoed here (their
    errors come back as exceptions)."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    options: dict[str, Any] = dict(include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    if address == LOCAL:
        options["num_cpus"] = allowed_cpus()
    else:
        options.pop("include_dashboard")  # a cluster's dashboard is its own
    joining = {k: v for k, v in JOIN.items() if k not in os.environ} if address != LOCAL else {}
    os.environ.update(joining)
    try:
        ray.init(address=address, **options)
    except Exception as exc:  # ConnectionError, a Ray Client without ray[client], a version mismatch, ...
        where = "start a local Ray" if address == LOCAL else f"join the Ray cluster at {address}"
        raise TenetError(f"cannot {where}: {_first_line(exc)}") from None
    finally:
        for name in joining:
            os.environ.pop(name, None)
    try:
        yield ray
    finally:
        ray.shutdown()


def unordered(fn: Callable[..., Any], jobs: Sequence[tuple], num_cpus: float = 1) -> Iterator[tuple[int, Any]]:
    """(index, fn(*job)) for every job as it finishes, each a Ray task on `num_cpus` cores; inside `session`."""
    ray = require_ray()
    task = _remote(ray, fn, num_cpus)
    refs = [task.remote(*job) for job in jobs]
    index = {ref: i for i, ref in enumerate(refs)}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield index[done[0]], _get(ray, done[0])
    finally:
        for ref in pending:  # a failure or Ctrl-C: a cluster must not go on with the rest
            ray.cancel(ref, force=True)


def ordered(fn: Callable[..., Any], jobs: Sequence[tuple], num_cpus: float = 1) -> Iterator[Any]:
    """fn(*job) for every job, in job order (all submitted at once); inside `session`."""
    ray = require_ray()
    task = _remote(ray, fn, num_cpus)
    refs = [task.remote(*job) for job in jobs]
    shown = 0
    try:
        for shown, ref in enumerate(refs, 1):
            yield _get(ray, ref)
    finally:
        for ref in refs[shown:]:
            ray.cancel(ref, force=True)


def _remote(ray: Any, fn: Callable[..., Any], num_cpus: float) -> Any:
    """fn as a Ray task of num_cpus cores, retried when its worker dies; refused where no node has
    that many cores (Ray would wait for one forever)."""
    largest = max((node["Resources"].get("CPU", 0.0) for node in ray.nodes() if node.get("Alive")), default=0.0)
    if num_cpus > largest:
        raise TenetError(f"a job needs {num_cpus:g} cores (--threads) but the largest Ray node has {largest:g}")
    return ray.remote(max_retries=MAX_RETRIES, num_cpus=num_cpus)(fn)


def put(value: Any) -> Any:
    """`value` in the object store once (a reference that tasks receive as the value); inside `session`."""
    return require_ray().put(value)


def _get(ray: Any, ref: Any) -> Any:
    """ray.get, with a job's own exception re-raised as the pool would (a TenetError stays one line)."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        if isinstance(cause, BaseException):
            raise cause from None
        raise
    except ray.exceptions.RayError as exc:  # worker died past its retries, out of memory, node lost
        raise TenetError(f"a Ray task failed ({type(exc).__name__}, after up to {MAX_RETRIES} retries): "
                         f"{_first_line(exc)}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
