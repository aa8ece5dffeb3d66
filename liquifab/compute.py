"""Where the heavy work runs: every distinct brick solve, fixator variant and sweep point is a task on Dask.

    >>> settings = resolve_settings(project.compute, scheduler=None)           # doctest: +SKIP
    >>> outcomes = run_tasks([Task("k0", "brick A", solve_cached, (spec, solver, root, key))], settings)  # doctest: +SKIP

``[compute] scheduler`` (or ``--scheduler``, or ``$LIQUIFAB_SCHEDULER``) chooses the engine:

* ``"local"`` (default): a ``distributed.LocalCluster`` of processes on this machine, one thread each, as many as
  cores (``[compute] workers``) and no more than there are tasks; a single task runs in this process (no cluster
  start-up). Workers are forked from this process where that is safe (:data:`START_METHOD`), run
  :func:`dask_setup` as they start (BLAS on one thread, Ctrl-C left to this process), and get the longest tasks
  first (:attr:`Task.priority`);
* ``"serial"``: in this process, one task after the other;
* ``"tcp://HOST:8786"``: a running Dask scheduler (``dask scheduler`` and ``dask worker`` processes that have
  this version of liquifab installed).

Results come back in the order the tasks were given, whatever finished first, so outputs do not depend on the
cluster. A task that raises a :class:`bricks.LiquifabError` comes back as a :class:`TaskFailure` carrying its
message (no Dask traceback); a worker that dies mid-task is replaced and its task run again by Dask (up to
``distributed.scheduler.allowed-failures`` times); Ctrl-C cancels the tasks and re-raises.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from bricks.errors import LiquifabError

__all__ = ["ComputeError", "ComputeSettings", "SCHEDULER_ENV", "Task", "TaskFailure", "engine_for",
           "resolve_settings", "run_tasks"]

SCHEDULER_ENV = "LIQUIFAB_SCHEDULER"
"""Environment variable choosing the engine (``local``, ``serial`` or an address); ``--scheduler`` overrides it,
it overrides ``[compute] scheduler``."""
MAX_WORKERS = 1024
"""Upper bound of ``[compute] workers`` (a sanity limit: more local processes than this is a typo)."""
CONNECT_TIMEOUT_S = 10.0
"""How long to wait for a remote scheduler before giving up with an error naming its address."""
POLL_S = 0.25
"""How often the progress display asks the scheduler what is running (a cheap call; 4 per second is smooth). A task
that finishes wakes the client at once (a done-callback sets an event the loop waits on): the last one's result is
not held up by a poll interval (a plain ``sleep(POLL_S)`` held it up to ``POLL_S``, half of it on average)."""
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
"""Local workers run without Dask's statistical profiler (it samples every stack each 10 ms, holding the GIL: a
solve, pure Python between numpy calls, took 1.7× as long in a worker as in this process) and without the nanny's
aggressive ``malloc_trim`` threshold (the solver allocates many short-lived arrays; measured +15 % time). For a
remote cluster start the workers with ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``."""
FORK = "fork"
SPAWN = "spawn"
START_METHOD = FORK if sys.platform.startswith("linux") else SPAWN
"""How the local cluster starts its worker processes. ``fork`` copies this process, whose modules (numpy, scipy, the
solver: :attr:`Task.imports`) are already loaded: 2 workers were up and warm in 0.4–0.5 s, against 6.2–7.6 s for
``spawn`` (a fresh interpreter importing distributed, numpy, scipy and the solver in each worker, measured at load
4.7 on 2 cores). ``spawn`` where fork is not safe: other platforms, and work whose libraries keep threads across a
fork (OpenCascade's thread pool: the fixator stage passes ``start_method=SPAWN``)."""
FORK_IMPORTS = ("liquifab.solving", "solver.shapes", "solver.solve")
"""Imported in this process before a forked local cluster starts, whatever the tasks: the solver (numpy, scipy,
triangle), which every solve and sweep-point task needs and which would otherwise be imported by each worker at its
first task. ``liquifab.solving`` itself imports them only when it solves (a run served from the cache never does)."""
WORKER_BLAS_THREADS = 1
"""BLAS / OpenMP threads in a local worker (set by :func:`dask_setup` with threadpoolctl): one worker process per
core already fills the cores, and a worker whose BLAS started a thread per core on top oversubscribes them."""
WORKER_PRELOAD = "liquifab.compute"
"""Module every local worker runs :func:`dask_setup` of when it starts (``distributed.worker.preload``)."""
_ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc)://\S+$")


class ComputeError(LiquifabError):
    """The compute engine cannot run the work: no scheduler at the address, a task whose workers kept dying."""


class ComputeSettings(BaseModel):
    """The ``[compute]`` table: where tasks run and where their results are kept."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scheduler: str = "local"
    """``"local"`` (a cluster of processes on this machine), ``"serial"`` (this process) or ``tcp://HOST:PORT``."""
    workers: Annotated[int, Field(ge=1, le=MAX_WORKERS)] | None = None
    """Processes of the local cluster (default: the number of cores); ignored for a remote scheduler."""
    cache: str | None = None
    """Result cache folder (``~`` expanded; ``"off"`` disables); ``$LIQUIFAB_CACHE`` overrides it."""

    @field_validator("scheduler")
    @classmethod
    def _scheduler(cls, value: str) -> str:
        value = value.strip()
        if value not in ("local", "serial") and not _ADDRESS.match(value):
            raise ValueError(f'must be "local" (processes on this machine), "serial" (in this process) or a scheduler '
                             f"address like tcp://HOST:8786 (got {value!r})")
        return value


def resolve_settings(configured: ComputeSettings | None, scheduler: str | None = None) -> ComputeSettings:
    """``configured`` (the project's ``[compute]``) with ``$LIQUIFAB_SCHEDULER`` and then ``scheduler`` (the
    command's ``--scheduler``) applied. A bad value is a :class:`ComputeError` naming where it came from."""
    settings = configured or ComputeSettings()
    for source, value in ((SCHEDULER_ENV, os.environ.get(SCHEDULER_ENV)), ("--scheduler", scheduler)):
        if value:
            try:
                settings = ComputeSettings.model_validate({**settings.model_dump(), "scheduler": value})
            except ValueError as error:
                message = error.errors()[0]["msg"].removeprefix("Value error, ") if hasattr(error, "errors") else error
                raise ComputeError(f"{source}: {message}") from None
    return settings


@dataclass(frozen=True)
class Task:
    """One unit of work: ``function(*args)`` (module-level and picklable: it may run on another machine).

    ``key`` is its Dask key (deterministic, e.g. from the cache key, so equal work on a shared cluster is one task);
    ``local_kwargs`` are passed only when the task runs alone in this process (a progress callback, say)."""

    key: str
    label: str
    function: Callable[..., Any]
    args: tuple = ()
    local_kwargs: dict = field(default_factory=dict)
    priority: float = 0.0
    """Larger runs first (the expected cost: the longest tasks start first, so no core idles at the end)."""
    imports: tuple[str, ...] = ()
    """Modules the task needs, imported in this process before a forked local cluster starts (its workers begin
    with them loaded)."""


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised a user error: the error's class name and message (the traceback stays on the worker)."""

    label: str
    kind: str
    message: str


def call_task(function: Callable[..., Any], args: tuple, kwargs: dict | None = None) -> Any:
    """Run a task; a :class:`LiquifabError` becomes a :class:`TaskFailure` (plain data, always picklable)."""
    try:
        return function(*args, **(kwargs or {}))
    except LiquifabError as error:
        return TaskFailure("", type(error).__name__, str(error))


def engine_for(settings: ComputeSettings, tasks: int) -> str:
    """``"serial"``, ``"local"`` or the scheduler address that :func:`run_tasks` uses for ``tasks`` tasks."""
    if settings.scheduler == "serial" or (settings.scheduler == "local" and tasks <= 1):
        return "serial"
    return settings.scheduler


def local_workers(settings: ComputeSettings, tasks: int) -> int:
    """Processes of the local cluster: ``workers`` or the cores, no more than the tasks."""
    return max(1, min(settings.workers or os.cpu_count() or 1, tasks))


def run_tasks(tasks: Sequence[Task], settings: ComputeSettings, *, console=None, title: str = "tasks",
              on_done: Callable[[int, Any], None] | None = None, start_method: str | None = None) -> list[Any]:
    """Run ``tasks`` on the engine of ``settings``; their results (or :class:`TaskFailure`) in the given order.

    ``on_done(index, outcome)`` is called as each finishes (in order when serial). Ctrl-C cancels what is left.
    ``start_method`` (``FORK`` / ``SPAWN``, default :data:`START_METHOD`) is how a local cluster starts its workers.

        >>> run_tasks([Task("k0", "one", str, (1,)), Task("k1", "two", str, (2,))], ComputeSettings())  # doctest: +SKIP
        ['1', '2']
    """
    if not tasks:
        return []
    engine = engine_for(settings, len(tasks))
    if engine == "serial":
        return _run_serial(tasks, console, title, on_done)
    return _run_distributed(tasks, settings, engine, console, title, on_done, start_method or START_METHOD)


_BLAS_LIMITS: list = []
"""The threadpoolctl limiter of this worker process (kept alive: the limit holds while it exists)."""


def dask_setup(worker=None) -> None:
    """Run by every local worker as it starts (:data:`WORKER_PRELOAD`): Ctrl-C is the client's to handle (a worker
    would print a KeyboardInterrupt traceback; the client cancels the tasks and stops the cluster), and BLAS runs
    :data:`WORKER_BLAS_THREADS` thread(s).

        >>> dask_setup()        # doctest: +SKIP
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # forked with it blocked (_quiet_start)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # an optional speed-up: without it the workers keep their libraries' defaults
        return
    _BLAS_LIMITS.append(threadpool_limits(limits=WORKER_BLAS_THREADS))


def _progress(console, title: str, total: int):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                        TextColumn("ETA"), TimeRemainingColumn(), TimeElapsedColumn(), console=console, transient=True,
                        disable=console is None)
    handle = progress.add_task(title, total=total, info="")
    return progress, handle


def _info(done: int, running: int, queued: int) -> str:
    return f"done {done} · running {running} · queued {queued}"


def _labelled(outcome: Any, task: Task) -> Any:
    if isinstance(outcome, TaskFailure):
        return TaskFailure(task.label, outcome.kind, outcome.message)
    return outcome


def _run_serial(tasks: Sequence[Task], console, title: str, on_done) -> list[Any]:
    if len(tasks) == 1:  # alone: its own progress (a solve shows its levels), no bar over one task
        outcome = _labelled(call_task(tasks[0].function, tasks[0].args, tasks[0].local_kwargs), tasks[0])
        if on_done:
            on_done(0, outcome)
        return [outcome]
    outcomes = []
    progress, handle = _progress(console, title, len(tasks))
    with progress:
        for k, task in enumerate(tasks):
            progress.update(handle, completed=k, info=_info(k, 1, len(tasks) - k - 1))
            outcomes.append(_labelled(call_task(task.function, task.args), task))
            if on_done:
                on_done(k, outcomes[-1])
        progress.update(handle, completed=len(tasks), info=_info(len(tasks), 0, 0))
    return outcomes


def _connect(settings: ComputeSettings, engine: str, tasks: Sequence[Task], start_method: str):
    """A ``(client, cluster or None)`` for the engine; ComputeError when it cannot be reached or started. Call it
    inside :func:`_interrupts_recorded`."""
    from distributed import Client

    try:
        if engine == "local":
            if start_method == FORK:  # the workers start with what the tasks need already imported
                for name in sorted({m for task in tasks
                                    for m in (*FORK_IMPORTS, task.function.__module__, *task.imports)}):
                    importlib.import_module(name)
            cluster = _local_cluster(local_workers(settings, len(tasks)), start_method)
            try:
                return Client(cluster, set_as_default=False), cluster
            except BaseException:
                cluster.close()
                raise
        return Client(engine, timeout=CONNECT_TIMEOUT_S, set_as_default=False), None
    except (OSError, TimeoutError) as error:
        where = "start a local cluster" if engine == "local" else f"reach the Dask scheduler at {engine}"
        raise ComputeError(f"compute: cannot {where}: {error} (check --scheduler / [compute] scheduler, or use "
                           f"--scheduler serial)") from None


@contextlib.contextmanager
def _interrupts_recorded(wake: threading.Event):
    """While a distributed run goes on (Dask's and the solver's imports, the cluster's start, the wait for the tasks,
    the close), a Ctrl-C is only recorded: the yielded list gets its signal number and ``wake`` is set, and the run's
    own loop raises KeyboardInterrupt where it can cancel the tasks and stop the cluster.

    Why not let the KeyboardInterrupt fly: raised wherever the main thread happened to be — inside Dask's, tornado's
    or an import's code — it was lost (some of that code catches everything: the run went on and wrote its files;
    seen on CI and reproduced under load) or ended the process by the signal itself.

        >>> with _interrupts_recorded(threading.Event()) as interrupted:   # doctest: +SKIP
        ...     wait_for_tasks(stop_when=lambda: interrupted)
    """
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():  # signals are the main thread's only
        yield caught
        return

    def record(signum, frame):
        caught.append(signum)
        wake.set()

    previous = signal.signal(signal.SIGINT, record)
    try:
        yield caught
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _quiet_start(start_method: str):
    """Worker processes started inside never see a Ctrl-C meant for this one (a worker interrupted while it starts
    prints a KeyboardInterrupt traceback). Forked: SIGINT is blocked in this thread while the cluster's threads and
    processes are made (they inherit the mask; :func:`dask_setup` then ignores it in the worker), and one that came
    meanwhile reaches :func:`_interrupts_recorded`'s handler as the block ends. Spawned: the nanny's new interpreters
    start with SIGINT unblocked whatever this thread's mask (measured: ``SigBlk`` 0 in ``/proc``), so SIGINT is ignored
    during the start (a disposition every process inherits, through exec too); a Ctrl-C in those seconds is lost."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN) if start_method == SPAWN else None
    try:
        yield
    finally:
        if handler is not None:
            signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _local_cluster(workers: int, start_method: str = START_METHOD):
    """A LocalCluster of ``workers`` processes, one thread each; its HTTP endpoint on a free port (``:0``: two runs
    at once do not fight over 8787)."""
    import dask
    from distributed import LocalCluster

    config = {**WORKER_CONFIG, "distributed.worker.multiprocessing-method": start_method,
              "distributed.worker.preload": [WORKER_PRELOAD]}
    with dask.config.set(config), _quiet_start(start_method):  # the nannies hand the configuration to the workers
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                            silence_logs=logging.CRITICAL)


def _running(client, futures: dict) -> int:
    """Tasks of ours a worker is processing (at most its thread count per worker)."""
    try:
        processing, threads = client.processing(), client.nthreads()
    except (OSError, TimeoutError):
        return 0
    keys = {f.key for f in futures}
    return sum(min(len(keys.intersection(k)), threads.get(w, 1)) for w, k in processing.items())


def _outcome(future, task: Task) -> Any:
    from distributed import KilledWorker

    try:
        return _labelled(future.result(), task)
    except KilledWorker as error:
        raise ComputeError(f"{task.label}: the workers running it died again and again ({error}); the task was "
                           f"given up (distributed.scheduler.allowed-failures)") from None
    except LiquifabError as error:  # raised outside call_task (unpickling, say): still the user's error
        return TaskFailure(task.label, type(error).__name__, str(error))


def _run_distributed(tasks: Sequence[Task], settings: ComputeSettings, engine: str, console, title: str,
                     on_done, start_method: str) -> list[Any]:
    finishing = threading.Event()  # set by any future as it finishes, and by a Ctrl-C: the loop below wakes at once
    with _interrupts_recorded(finishing) as interrupted:
        client, cluster = _connect(settings, engine, tasks, start_method)
        futures: dict = {}
        try:
            for k in sorted(range(len(tasks)), key=lambda k: (-tasks[k].priority, k)):  # the longest first
                task = tasks[k]
                future = client.submit(call_task, task.function, task.args, key=task.key, pure=False, retries=0,
                                       priority=task.priority)
                futures.setdefault(future, []).append(k)
            for future in futures:
                future.add_done_callback(lambda _: finishing.set())
            outcomes: list[Any] = [None] * len(tasks)
            pending = set(futures)
            progress, handle = _progress(console, f"{title} ({_engine_name(engine, client)})", len(tasks))
            with progress:
                while pending and not interrupted:
                    finishing.clear()
                    finished = {future for future in pending if future.done()}
                    if not finished:
                        finishing.wait(POLL_S)
                        finished = {future for future in pending if future.done()}
                    pending -= finished
                    for future in finished:
                        for k in futures[future]:
                            outcomes[k] = _outcome(future, tasks[k])
                            if on_done:
                                on_done(k, outcomes[k])
                    done = sum(len(futures[f]) for f in futures if f not in pending)
                    running = _running(client, {f: 0 for f in pending})
                    progress.update(handle, completed=done, info=_info(done, running, len(tasks) - done - running))
            if interrupted:  # at any point of the run, the last task's end included: nothing is written
                raise KeyboardInterrupt
            return outcomes
        except BaseException:  # Ctrl-C or a failure: nothing of ours keeps running
            try:
                client.cancel(list(futures), force=True)
            except Exception:  # noqa: BLE001 - the client may already be gone; the original error matters
                pass
            raise
        finally:
            _close(client, cluster)


def _engine_name(engine: str, client) -> str:
    try:
        workers = len(client.nthreads())
    except (OSError, TimeoutError):
        workers = 0
    where = "local cluster" if engine == "local" else engine
    return f"{where}, {workers} worker{'s' if workers != 1 else ''}"


def _close(client, cluster) -> None:
    start = time.perf_counter()
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()
    logging.getLogger(__name__).debug("closed the compute engine in %.2f s", time.perf_counter() - start)
