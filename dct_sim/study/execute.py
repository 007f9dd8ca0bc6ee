"""Where the points run: local worker processes, or a Dask distributed cluster.

Both yield ``(point, row)`` as points finish (any order); a point whose task itself was lost
(a worker process died, the cluster went away) yields ``(point, None)`` and is not recorded,
so a rerun does it again. ``run_point`` turns every error of the simulation into a row.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from typing import Iterator

from dct_sim.study.definition import StudyError
from dct_sim.study.point import base_config, run_point


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                       # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _warm(config_path: str) -> None:
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the command's: it stops the pool
    base_config(config_path)                      # load the scenario once per worker


def run_local(points: list[dict], config_path: str, engine, exchange_step_s, workers: int
              ) -> Iterator[tuple[dict, dict | None]]:
    """A pool of ``workers`` processes (fork: they start in milliseconds)."""
    ctx = multiprocessing.get_context("fork")
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_warm,
                                  initargs=(config_path,))
    try:
        futures = {pool.submit(run_point, p, config_path, engine, exchange_step_s): p
                   for p in points}
        for fut in cf.as_completed(futures):
            try:
                yield futures[fut], fut.result()
            except cf.process.BrokenProcessPool:
                yield futures[fut], None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def connect(address: str, timeout_s: float = 5.0):
    """A ``distributed.Client`` of the scheduler at ``address``, or one StudyError line."""
    import logging
    from distributed import Client
    logging.getLogger("distributed").setLevel(logging.ERROR)   # no connection-retry chatter
    try:
        return Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as err:
        raise StudyError(f"--scheduler {address}: cannot connect to a Dask scheduler "
                         f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else 'no answer'})"
                         ) from None


def run_dask(points: list[dict], config_path: str, engine, exchange_step_s, client,
             study_digest: str) -> Iterator[tuple[dict, dict | None]]:
    """Every point a task on the cluster of ``client`` (a scheduler address or a
    ``distributed.Client``, closed at the end); the workers must import this dct_sim."""
    from distributed import as_completed
    if isinstance(client, str):
        client = connect(client)
    address = client.scheduler.address
    try:
        if not client.scheduler_info().get("workers"):
            client.wait_for_workers(1, timeout=30)
        futures = client.map(run_point, points, config_path=config_path, engine=engine,
                             exchange_step_s=exchange_step_s, pure=False,
                             key=[f"dct-sim-{study_digest[:12]}-{p['point_id']}" for p in points])
        by_key = {f.key: p for f, p in zip(futures, points)}
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception:   # noqa: BLE001  (task lost: worker died, cluster gone)
                row = None
            yield by_key[fut.key], row
            fut.release()
    except TimeoutError:
        raise StudyError(f"--scheduler {address}: no worker joined the cluster in 30 s") from None
    finally:
        client.close()
