"""Every case with every law: in this process, in a pool of worker processes, or on a
Dask cluster; results put back in case order."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Iterable, Iterator, Sequence

from dualarm_controller.laws import LAWS
from dualarm_msgs_util.errors import ConfigError

from .cases import SweepCase
from .config import SweepConfig
from .scoring import evaluate

DIRECTION_MODES = ("robust", "paper")


def run_task(task: tuple[SweepCase, str, str, SweepConfig]) -> dict:
    """One (case, law, mode) in whatever process runs it: pool worker or cluster worker."""
    case, law, mode, config = task
    return evaluate(case, law, mode, config)


Progress = Callable[[str, int, int], None]


def _pool_context() -> multiprocessing.context.BaseContext:
    # Workers fork from a clean server that imported this module once (models and
    # numpy loaded there), never from the caller: a caller with DDS threads running
    # (a test process, a node) must not be forked.
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([__name__])
    return ctx


def _local_results(tasks: list[tuple], jobs: int, pool) -> Iterator[dict]:
    if jobs == 1 or pool is None:
        return map(run_task, tasks)
    return pool.imap_unordered(run_task, tasks, chunksize=1)


def _cluster_results(tasks: list[tuple], client) -> Iterator[dict]:
    from distributed import KilledWorker, as_completed

    futures = client.map(run_task, tasks, pure=False)
    for future in as_completed(futures):
        try:
            yield future.result()
        except (ImportError, OSError, ConfigError, KilledWorker) as exc:  # the workers' lot
            raise ConfigError("--cluster", "", f"a worker failed ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}); every "
                              "worker needs dualarm installed and the sweep's files") from exc


def run_sweep(cases: Sequence[SweepCase], laws: Sequence[str], config: SweepConfig,
              mode: str = "robust", jobs: int = 1, cluster: str | None = None,
              progress: Progress | None = None) -> dict[str, dict]:
    """Every case with every law, one law after the other (so each law has its own wall
    time): {law: {"results": [...] in case order, "wall_time_s": s}}. With jobs > 1 a
    script must call this under `if __name__ == "__main__":`: worker processes import
    the main module, as with any multiprocessing start method but fork."""
    check_laws(laws)
    if mode not in DIRECTION_MODES:
        raise ValueError(f"unknown direction mode '{mode}' (known: "
                         f"{', '.join(DIRECTION_MODES)})")
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    pool = client = None
    try:
        if cluster:
            client = _connect(cluster)
        elif jobs > 1:
            pool = _pool_context().Pool(min(jobs, len(cases)))
        out: dict[str, dict] = {}
        for law in laws:
            tasks = [(case, law, mode, config) for case in cases]
            started = time.perf_counter()
            results = []
            stream = (_cluster_results(tasks, client) if client is not None
                      else _local_results(tasks, jobs, pool))
            for result in stream:
                results.append(result)
                if progress is not None:
                    progress(law, len(results), len(tasks))
            results.sort(key=lambda r: r["case"].index)
            out[law] = {"results": results, "wall_time_s": time.perf_counter() - started}
        if pool is not None:
            pool.close()
            pool.join()
        return out
    finally:
        if pool is not None:
            pool.terminate()  # at once on Ctrl-C or an error; a no-op after join()
        if client is not None:
            client.close()


def _connect(address: str):
    """A client of an existing Dask scheduler (tcp://host:port)."""
    from distributed import Client

    try:
        return Client(address, timeout=CLUSTER_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:  # Dask's: no scheduler, a bad address
        raise ConfigError(f"--cluster {address}", "", f"cannot reach a Dask scheduler there "
                          f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                          ) from None


#: How long `--cluster` waits for the scheduler before giving up (s).
CLUSTER_CONNECT_TIMEOUT_S = 10.0


def check_laws(laws: Iterable[str]) -> list[str]:
    names = list(laws)
    if not names:
        raise ConfigError("--laws", "", "give at least one law")
    for name in names:
        if name not in LAWS:
            raise ConfigError("--laws", "", f"unknown law '{name}' (known: {', '.join(LAWS)})")
    return names

