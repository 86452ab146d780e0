"""Sweeps on a Dask cluster (the optional extra ``[cluster]``: ``distributed``).

``--cluster local`` starts a ``LocalCluster`` of ``--jobs`` single-threaded worker
processes on this machine; ``--cluster tcp://HOST:PORT`` (or ``SKISTUNT_CLUSTER`` in the
environment) uses a running scheduler, with workers started by ``dask worker`` on any
machines that have the project installed. Every case is one task,
``scenarios.workers.run_case``: the worker runs it in a temporary folder of its own and
sends the files back, and the driver writes them (no shared file system).

Before the first task the driver asks every worker for its fingerprint (project version
and source hash, and the hash of each GP file the sweep uses) and sends tasks only to the
workers that match its own; the others are named on stderr, and a sweep with no matching
worker stops with one line. A task whose worker fails (the process dies, or the task
raises) is sent again once; if it fails again the case is a row with ``error`` and no
record on disk, so ``--resume`` runs it again.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import socket
import sys
import uuid
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

from scenarios.workers import (
    Case,
    CaseResult,
    RunFn,
    RunSettings,
    bad_input_types,
    ensure_gp_files,
    fingerprint,
    lost_result,
    mismatch,
    run_case,
)

ENV_VAR = "SKISTUNT_CLUSTER"
_ADDRESS = re.compile(r"^(tcp|tls)://[A-Za-z0-9_.\-\[\]:]+:\d+$")
CONNECT_TIMEOUT_S = 10.0


class ClusterError(RuntimeError):
    """The cluster cannot be used (no ``distributed``, no scheduler, no matching worker):
    bad input for the command line (one line, exit 2)."""


def resolve_address(option: str | None) -> str | None:
    """``--cluster`` or else ``$SKISTUNT_CLUSTER``: ``"local"``, ``tcp://HOST:PORT``, or
    None for the local process pool."""
    address = option if option is not None else (os.environ.get(ENV_VAR) or None)
    if address is None:
        return None
    address = address.strip()
    if address != "local" and not _ADDRESS.match(address):
        source = "--cluster" if option is not None else ENV_VAR
        raise ClusterError(f"{source} {address!r}: expected local or tcp://HOST:PORT")
    return address


def require_distributed() -> Any:
    """The ``distributed`` module, or a one-line ClusterError saying how to install it."""
    try:
        import distributed
    except ModuleNotFoundError:
        raise ClusterError(
            "--cluster needs Dask's distributed package: pip install -e '.[cluster]'"
        ) from None
    return distributed


def worker_fingerprint(plants: Sequence[str], settings: RunSettings) -> tuple[str, dict[str, Any]]:
    """(host, fingerprint) of the process this runs in (sent to every worker)."""
    return socket.gethostname(), fingerprint(plants, settings)


@contextlib.contextmanager
def connect(address: str, jobs: int) -> Iterator[Any]:
    """A ``distributed.Client`` on a new LocalCluster (``"local"``: ``jobs`` worker
    processes, one thread each) or on the scheduler at ``address``."""
    distributed = require_distributed()
    import dask

    if address == "local":
        from scenarios.sweep import single_thread_env

        # A worker that dies fails its task at once; the driver sends it again (once). The
        # rest takes CPU from the runs on a machine with no core to spare, for what nobody
        # reads here (no dashboard): the workers' statistical profiler (every thread's stack
        # every 10 ms), the event loops' health check (every 20 ms), the memory monitor
        # (psutil every 100 ms; 1 s still stops a runaway worker) and the system monitor.
        settings = {
            "distributed.scheduler.allowed-failures": 0,
            "distributed.worker.profile.enabled": False,
            "distributed.admin.tick.interval": "200ms",
            "distributed.worker.memory.monitor-interval": "1s",
            "distributed.admin.system-monitor.interval": "2s",
        }
        with dask.config.set(settings), single_thread_env():
            cluster = distributed.LocalCluster(
                n_workers=jobs,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            try:
                with distributed.Client(cluster) as client:
                    client.wait_for_workers(jobs)
                    yield client
            finally:
                cluster.close()
        return
    try:
        client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"--cluster {address}: no scheduler answers ({exc})") from None
    with client:
        yield client


def matching_workers(
    client: Any, expected: dict[str, Any], plants: Iterable[str], settings: RunSettings
) -> list[str]:
    """Addresses of the workers whose fingerprint equals ``expected``; each other worker is
    named on stderr. ClusterError if none matches."""
    answers = client.run(worker_fingerprint, sorted(set(plants)), settings, on_error="return")
    ok, refused = [], []
    for addr, answer in sorted(answers.items()):
        if isinstance(answer, BaseException):
            refused.append(f"{addr}: {type(answer).__name__}: {answer}")
            continue
        host, fp = answer
        why = mismatch(expected, fp)
        if why:
            refused.append(f"{addr} ({host}): {why}")
        else:
            ok.append(addr)
    for line in refused:
        print(f"cluster: refused worker {line}", file=sys.stderr)
    if not ok:
        first = refused[0] if refused else "the scheduler has no workers"
        raise ClusterError(f"no worker matches this project and GP ({first})")
    return ok


def dask_results(
    cases: Sequence[Case],
    settings: RunSettings,
    address: str,
    *,
    jobs: int = 2,
    run_fn: RunFn | None = None,
) -> Iterator[CaseResult]:
    """Run the cases on the cluster at ``address`` (module docstring), as they finish."""
    if not cases:
        return
    distributed = require_distributed()
    plants = {settings.plant or c.spec.plant for c in cases}
    ensure_gp_files(plants, settings)
    expected = fingerprint(plants, settings)
    with connect(address, jobs) as client:
        ok = matching_workers(client, expected, plants, settings)
        tag = uuid.uuid4().hex[:8]

        def submit(case: Case, attempt: int) -> Any:
            return client.submit(
                run_case, case, settings, run_fn, expected,
                key=f"skistunt-{tag}-{case.index}-{attempt}", pure=False,
                workers=ok, allow_other_workers=False,
            )  # fmt: skip

        pending = {submit(c, 1): (c, 1) for c in cases}
        done = distributed.as_completed(list(pending))
        try:
            for fut in done:
                case, attempt = pending.pop(fut)
                try:
                    result = fut.result()
                except bad_input_types():
                    raise
                except Exception as exc:  # the worker died or the task raised
                    if attempt == 1:
                        again = submit(case, 2)
                        pending[again] = (case, 2)
                        done.add(again)
                        continue
                    yield lost_result(case, settings, "worker lost twice", exc)
                    continue
                yield result
        finally:
            for fut in pending:
                fut.cancel()
