"""Ray, where a command fans out (``results --ray``, ``scan --ray``, ``fix --from-report
--ray``): one task per agent (per agent × attack for a scan), Ray doing the scheduling.
robustcheck only defines the tasks; every evaluation and fine-tuning is seeded, so a
task's result is the serial run's."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from robustcheck.errors import UsageError


@contextmanager
def ray_session(address: str) -> Iterator[Any]:
    """The ``ray`` module, connected to the cluster at ``address`` (``""``: a local Ray
    on this machine's cores, ``auto``: the one ``ray start`` runs here or
    ``RAY_ADDRESS`` names, ``ray://HEAD:10001``: a remote one through Ray Client). A
    session started here is shut down on leaving; one the caller started is left open."""
    try:
        import ray
    except ImportError:
        raise UsageError(
            "--ray needs Ray: pip install 'pytest-robustcheck[ray]' (or drop --ray)"
        ) from None
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address or None, include_dashboard=False, log_to_driver=False)
        except (ValueError, ConnectionError, RuntimeError) as e:  # (Ray's, for a bad address)
            raise UsageError(_connect_error(address, e)) from None
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _connect_error(address: str, e: Exception) -> str:
    """One line for a Ray cluster that could not be reached at ``address``."""
    why = (str(e).strip().splitlines() or [type(e).__name__])[0]
    if address.startswith("ray://") and "ray[client]" in str(e):
        return (
            f"--ray {address} is a Ray Client address: pip install 'ray[client]' (or use HEAD:6379)"
        )
    return (
        f"--ray {address}: no Ray cluster there ({why}): give a running cluster's address "
        "(auto, HEAD:6379 or ray://HEAD:10001), or --ray alone for a local Ray"
    )


def run_tasks(
    fn: Callable[..., Any],
    calls: Iterable[tuple[Any, ...]],
    address: str,
    on_done: Callable[[Any], None] | None = None,
    num_cpus: int = 1,
) -> list[Any]:
    """``fn(*args)`` for each of ``calls`` as Ray tasks, each reserving ``num_cpus`` (the
    threads it runs: a training's); results in order. ``calls`` is consumed once
    connected (a generator reads its inputs only then). ``on_done`` sees each result as
    its task finishes (in finishing order: progress). A :class:`UsageError` when no node
    of the cluster has ``num_cpus`` CPUs (Ray would wait for one for ever)."""
    with ray_session(address) as ray:
        largest = max((n.get("Resources", {}).get("CPU", 0) for n in ray.nodes()
                       if n.get("Alive", True)), default=0)  # fmt: skip
        if num_cpus > largest:
            raise UsageError(
                f"each task runs {num_cpus} threads and the largest node of the Ray cluster has "
                f"{largest:g} CPUs: ask for fewer (--threads {int(largest) or 1})"
            )
        task = ray.remote(num_cpus=num_cpus)(fn)
        refs = [task.remote(*args) for args in calls]
        if on_done is None:
            return list(ray.get(refs))
        done: dict[Any, Any] = {}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            done[ready[0]] = ray.get(ready[0])
            on_done(done[ready[0]])
        return [done[r] for r in refs]
