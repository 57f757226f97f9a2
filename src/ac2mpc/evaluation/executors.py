"""Where jobs run: a local process pool (default) or Ray (optional, ``pip install
ac2mpc[ray]``; a cluster's address in ``RAY_ADDRESS``, else a local instance)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from ac2mpc.errors import ParameterError

EXECUTORS = ("process", "ray")


class ProcessExecutor:
    def __init__(self, workers: int) -> None:
        self._pool = ProcessPoolExecutor(max_workers=workers)

    def run(self, jobs: list[tuple[Callable, tuple]]) -> Iterator[Any]:
        """Run the jobs, yielding each result as it finishes (in any order)."""
        futures = [self._pool.submit(fn, *args) for fn, args in jobs]
        for f in as_completed(futures):
            yield f.result()

    def close(self) -> None:
        self._pool.shutdown()


class RayExecutor:
    def __init__(self, workers: int) -> None:
        try:
            import ray
        except ImportError:
            raise ParameterError("--executor ray needs Ray: pip install 'ac2mpc[ray]'") from None
        self.ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            address = os.environ.get("RAY_ADDRESS")
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)

    def run(self, jobs: list[tuple[Callable, tuple]]) -> Iterator[Any]:
        ray = self.ray
        pending = [ray.remote(num_cpus=1)(fn).remote(*args) for fn, args in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    def close(self) -> None:
        if self._owned:
            self.ray.shutdown()


def make_executor(kind: str, workers: int):
    if kind == "process":
        return ProcessExecutor(workers)
    if kind == "ray":
        return RayExecutor(workers)
    raise ParameterError(f"executor = {kind!r}; choose one of {', '.join(EXECUTORS)}")
