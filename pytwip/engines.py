"""Where a batch study's tasks run: local worker processes or a Dask cluster.

One implementation for the applications that split N vehicles into tasks
(``pytwip sweep``, ``pytwip mc``): each gives a picklable module-level
function ``fn(task) -> result`` and its tasks, and reads the results as they
complete (in completion order, not task order).
"""
from __future__ import annotations

import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterator, Sequence, Type


#: the engines a study can run on
ENGINES = ("local", "dask")


def require_dask(error: Type[Exception], option: str) -> None:
    """Raise ``error`` naming ``option`` when dask's distributed scheduler is not
    installed (an optional dependency: pip install 'pytwip[cluster]')."""
    try:   # dask is an optional dependency: imported only to see it is there
        import distributed  # noqa: F401
    except ImportError:
        raise error(f"{option} needs dask's distributed scheduler: "
                    "pip install 'pytwip[cluster]' (or 'dask[distributed]')") from None


def run_local(fn: Callable, tasks: Sequence, workers: int) -> Iterator:
    """The results of ``fn`` over ``tasks`` in ``workers`` processes (in this
    process when there is one worker or one task)."""
    if workers == 1 or len(tasks) == 1:
        for t in tasks:
            yield fn(t)
        return
    ctx = mp.get_context("spawn" if sys.platform == "darwin" else "fork")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        for f in as_completed([ex.submit(fn, t) for t in tasks]):
            yield f.result()


def run_dask(fn: Callable, tasks: Sequence, workers: int, address, error: Type[Exception],
             option: str) -> Iterator:
    """The same on Dask: the scheduler at ``address``, or a local cluster of
    ``workers`` single-threaded processes. Raises ``error`` naming ``option``
    when dask's distributed scheduler is not installed."""
    require_dask(error, option)
    # dask is optional (require_dask checked it is installed): imported here
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_completed  # (optional, as above)
    cluster = None
    if address:
        client = Client(address)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        for f in dask_completed(client.map(fn, tasks, pure=False)):
            yield f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
