"""Run a batch of pure tasks on a :class:`glvol.batch.cluster.Cluster`: results, failures, Ctrl-C.

:func:`run_tasks` submits ``function(*shared, task)`` for every task (``shared``, e.g. the CT, is
sent to the workers once: ``Client.scatter(broadcast=True)``), and hands each result to
``on_result`` as it arrives, in completion order. Dask retries a task whose worker died (the
scheduler's ``allowed-failures``, 3 by default) on another worker; a task that raises is a
:class:`TaskFailure` carrying its description, the error and the worker, and the batch goes on. On
Ctrl-C the pending tasks are cancelled and :func:`run_tasks` returns with ``interrupted`` set:
whatever ``on_result`` kept is kept. In-process (no client) the same function runs here, task after
task, with the same failure and Ctrl-C handling.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field

from .progress import Progress


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised.

    Attributes
    ----------
    task : dict
        The task's description (``describe(task)``): enough to rerun it by hand.
    error : str
        ``ExceptionType: message`` (one line).
    worker : str
        Where it ran ("this process", or the worker's address).
    traceback : str
        The remote traceback, for ``--verbose`` reports and logs.
    """

    task: dict
    error: str
    worker: str
    traceback: str = field(default="", repr=False)

    def line(self) -> str:
        return f"task {self.task} failed on {self.worker}: {self.error}"


@dataclass
class BatchReport:
    """What :func:`run_tasks` did.

    Attributes
    ----------
    results : list
        The results, in completion order.
    failures : list of TaskFailure
    interrupted : bool
        Ctrl-C stopped the batch; ``results`` holds what finished before.
    elapsed_s : float
        Wall time from the start (sending ``shared``) to the last result.
    shared_s : float
        Of which sending ``shared`` to the workers took (0 in this process).
    """

    results: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    interrupted: bool = False
    elapsed_s: float = 0.0
    shared_s: float = 0.0


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def run_tasks(function, tasks, *, cluster=None, shared=(), describe=None, on_result=None, progress: Progress = None,
              key_of=None) -> BatchReport:
    """Run ``function(*shared, task)`` for every task.

    Parameters
    ----------
    function : callable
        A module-level function (workers import it by name); pure in its arguments.
    tasks : sequence
        The tasks' inputs (picklable).
    cluster : glvol.batch.cluster.Cluster, optional
        Where to run; None or an in-process cluster: here.
    shared : tuple
        Arguments common to every task, sent once to each worker.
    describe : callable, optional
        ``task -> dict`` for failure reports; default ``{"task": index}``.
    on_result : callable, optional
        ``(task, result) -> None`` for every result, on the client as it arrives (write it, log it).
    progress : Progress, optional
        Updated per finished task; failures are reported through it.
    key_of : callable, optional
        ``task -> str``, the Dask key of a task (its hash: equal tasks are computed once).

    Returns
    -------
    BatchReport
    """
    tasks = list(tasks)
    position = {id(t): i for i, t in enumerate(tasks)}
    describe = describe or (lambda t: {"task": position[id(t)]})
    report = BatchReport()
    t0 = time.perf_counter()
    client = getattr(cluster, "client", None)

    def finished(task, result):
        report.results.append(result)
        if on_result is not None:
            on_result(task, result)
        if progress is not None:
            progress.update()

    def failed(task, error: str, worker, tb):
        failure = TaskFailure(describe(task), error, worker, tb)
        report.failures.append(failure)
        if progress is not None:
            progress.failure(f"glvol: {failure.line()}")
            progress.update(failed=True)

    if client is None:
        try:
            for task in tasks:
                try:
                    result = function(*shared, task)
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # a failed task is reported with its input; the batch goes on
                    failed(task, _one_line(exc), "this process", traceback.format_exc())
                    continue
                finished(task, result)
        except KeyboardInterrupt:
            report.interrupted = True
        report.elapsed_s = time.perf_counter() - t0
        return report

    from distributed import as_completed

    futures = {}
    try:
        scattered = [client.scatter(value, broadcast=True, hash=False) for value in shared]
        report.shared_s = time.perf_counter() - t0
        for task in tasks:
            kwargs = {"key": f"{function.__name__}-{key_of(task)}"} if key_of is not None else {"pure": False}
            futures[client.submit(_guarded, function, *scattered, task, **kwargs)] = task
        for future in as_completed(list(futures)):
            task = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as exc:  # not the task's own error: its workers died (KilledWorker), or it was lost
                failed(task, _one_line(exc), "the cluster", "")
            else:
                if isinstance(outcome, _Erred):
                    failed(task, outcome.error, outcome.worker, outcome.traceback)
                else:
                    finished(task, outcome)
            future.release()
    except KeyboardInterrupt:
        report.interrupted = True
        if futures:
            try:
                client.cancel(list(futures), force=True)
            except Exception as exc:  # the cluster may be gone already; what is done is kept either way
                if progress is not None:
                    progress.write(f"glvol: the pending tasks could not be cancelled ({_one_line(exc)})")
    report.elapsed_s = time.perf_counter() - t0
    return report


@dataclass(frozen=True)
class _Erred:
    """A task's exception as it travels back from a worker (with the worker's address)."""

    error: str
    worker: str
    traceback: str


def _guarded(function, *args):
    """``function(*args)`` on a worker; an exception comes back as :class:`_Erred` naming the worker."""
    try:
        return function(*args)
    except Exception as exc:  # reported with its input by run_tasks; the batch goes on
        try:
            from distributed import get_worker

            worker = get_worker().address
        except ValueError:
            worker = "a worker"
        return _Erred(_one_line(exc), worker, traceback.format_exc())
