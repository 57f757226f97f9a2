"""Where jobs run: a local process pool (default) or Ray (optional, ``pip install
ac2mpc[ray]``; a cluster's address in ``RAY_ADDRESS``, else a local instance)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ac2mpc.errors import ParameterError
from ac2mpc.files import close_inherited_holds

EXECUTORS = ("process", "ray")
MAX_WORKERS = 256
"""The most workers a pool (or a Ray instance) may be asked for: far more than the jobs of a
reproduction on any machine, and a bound on the processes a typo can start."""


INTERRUPT_GRACE_S = 1.0
"""After an interrupt, how long the workers get to stop by themselves (their running job
raises KeyboardInterrupt, and atomic writes remove their temporary files) before they are
killed."""


_IN_JOB = False
"""In a worker: whether a job is running (an interrupt then stops it, so that its atomic
writes clean up); an idle worker has nothing to clean up."""


_STOPPING = False
"""In a worker: whether an interrupt (or its parent's death) has come; the running job then
unwinds, and the worker leaves instead of taking the next job (the pool's worker loop
reports the interrupt as the job's result and goes on)."""


def _worker_sigint(signum, frame) -> None:
    global _STOPPING
    _STOPPING = True
    if _IN_JOB:
        raise KeyboardInterrupt
    os._exit(130)  # idle, between jobs: leave quietly (no traceback on the terminal)


def _die_with_parent() -> None:
    """Have the kernel send this process SIGTERM when its parent dies (Linux's
    ``PR_SET_PDEATHSIG``): a worker of a killed CLI went on with its job for minutes, holding
    its folder's lock and the caller's pipes. Elsewhere: nothing. The parent is whichever
    process started this one (the CLI under fork, a fork server under forkserver)."""
    parent = os.getppid()
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request took effect
        os._exit(130)


def _worker_init() -> None:
    close_inherited_holds()
    _die_with_parent()
    signal.signal(signal.SIGINT, _worker_sigint)
    # SIGTERM alike: a worker forked from the CLI inherits its handler (raise
    # KeyboardInterrupt), and the pool SIGTERMs its workers when one that left on an
    # interrupt made it broken; an idle worker then printed a traceback
    signal.signal(signal.SIGTERM, _worker_sigint)


def _call(fn: Callable, args: tuple) -> Any:
    global _IN_JOB
    _IN_JOB = True
    try:
        return fn(*args)
    finally:
        _IN_JOB = False
        if _STOPPING:
            # the job has unwound (its atomic writes removed their temporary files): leave.
            # A worker of a SIGKILLed CLI (its death signal comes once) once took the next
            # queued job, wrote into the folder without its lock, then waited for ever on
            # the dead parent's pipe, holding the caller's terminal
            os._exit(130)


class WorkerLost(RuntimeError):
    """A worker process died in a job (a signal, the system out of memory): the command
    stops with this one-line reason, the runs finished so far kept."""


class ProcessExecutor:
    def __init__(self, workers: int) -> None:
        self._pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)

    def run(self, jobs: list[tuple[Callable, tuple]]) -> Iterator[Any]:
        """Run the jobs, yielding each result as it finishes (in any order). On an
        interrupt (KeyboardInterrupt, which the CLI also raises on SIGTERM) the queued jobs
        are cancelled and the running ones stopped before the interrupt propagates."""
        futures = [self._pool.submit(_call, fn, args) for fn, args in jobs]
        try:
            for f in as_completed(futures):
                yield f.result()
        except BrokenProcessPool:
            self.stop()
            raise WorkerLost(
                "a worker process died in a job (killed by a signal or by the system, out "
                "of memory say; a Ctrl-C sent to a command started in the background, which "
                "ignores it, reaches only its workers): the runs finished so far are kept; "
                "re-run the same command to resume") from None
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Cancel queued jobs, interrupt the running ones, kill what has not stopped within
        INTERRUPT_GRACE_S."""
        processes = list((self._pool._processes or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            if proc.is_alive() and proc.pid is not None:
                try:
                    os.kill(proc.pid, signal.SIGINT)
                except ProcessLookupError:  # it ended since is_alive (a worker that died)
                    pass
        deadline = time.monotonic() + INTERRUPT_GRACE_S
        for proc in processes:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)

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
            # Ray's core installs its own SIGTERM handler (a native stack dump, exit 1) over
            # the CLI's, which stops like Ctrl-C; the CLI's is put back
            main = threading.current_thread() is threading.main_thread()
            previous = signal.getsignal(signal.SIGTERM) if main else None
            address = os.environ.get("RAY_ADDRESS")
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)

    def run(self, jobs: list[tuple[Callable, tuple]]) -> Iterator[Any]:
        ray = self.ray
        pending = [ray.remote(num_cpus=1)(fn).remote(*args) for fn, args in jobs]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                yield ray.get(done[0])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        if self._owned:
            self.ray.shutdown()


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def default_workers() -> int:
    """Two workers, the machine the figures were measured on, or one where only one CPU is
    usable."""
    return min(2, usable_cpus())


def check_workers(workers: int, executor: str = "process") -> int:
    """``workers`` for ``executor``: an integer in [1, MAX_WORKERS], and for the local
    process pool at most :func:`usable_cpus`. More processes than CPUs finish no sooner (each
    job is one core's work) and each holds its own imports and models: 200 workers on 2 CPUs
    took a quick reproduction 4.5 min instead of 1. Ray's workers may be a cluster's."""
    if isinstance(workers, bool) or not isinstance(workers, int) \
            or not 1 <= workers <= MAX_WORKERS:
        raise ParameterError(f"workers = {workers!r} must be an integer in [1, {MAX_WORKERS}]")
    cpus = usable_cpus()
    if executor == "process" and workers > cpus:
        raise ParameterError(f"workers = {workers} is more than the {cpus} CPUs this machine "
                             f"gives the process: allowed [1, {cpus}] with the process "
                             "executor (the ray executor may spread over a cluster)")
    return workers


def make_executor(kind: str, workers: int):
    check_workers(workers, kind)
    if kind == "process":
        return ProcessExecutor(workers)
    if kind == "ray":
        return RayExecutor(workers)
    raise ParameterError(f"executor = {kind!r}; choose one of {', '.join(EXECUTORS)}")
