"""Where a campaign's walks run (`campaign.run_campaign(jobs=<executor>)`, `rabbit-cbf
campaign --executor`): `ProcessExecutor`, a pool of worker processes on this machine (the
default), or `DaskExecutor`, Dask distributed: a `LocalCluster` of worker processes on this
machine, or the workers of a running cluster (`--scheduler ADDRESS`, `--scheduler-file
PATH`).

An executor is a context manager, reentrant: a robustness map opens it once for all its
points, each point's campaign opens it again (a no-op). Open, `results(fn, tasks)` is a
context manager giving fn(task) for every task in the order they finish; leaving it early (an
error, Ctrl-C) stops the tasks still queued. The unit of work is one walk: a walk takes
seconds, Dask's overhead per task is milliseconds (measured, docs/cluster.md), so walks are
not batched.

A Dask worker may be another machine: it must import rabbit_cbf and run the same generated
code. The client refuses a worker whose generated code differs (`generated.code_hash`, the
sha256 of its shared library) with `GeneratedCodeMismatch`, naming the worker and both
hashes: every worker connected when the executor opens is checked then, and every task
checks its worker again before it walks (a worker that joined later).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import multiprocessing
import os
from pathlib import Path

from rabbit_cbf.errors import GeneratedCodeMismatch
from rabbit_cbf.runs.campaign_workers import dask_loggers, init_worker

EXECUTORS = ("processes", "dask")
"""--executor's choices: "processes" (`ProcessExecutor`), "dask" (`DaskExecutor`)."""
CONNECT_TIMEOUT_S = 5.0
"""How long `DaskExecutor` tries to reach a scheduler before it gives up."""
DASK_EXTRA = "pip install 'rabbit_cbf[dask]'"
WORKER_PRELOAD = "rabbit_cbf.runs.campaign_workers"
"""The module each local cluster's worker process preloads (its `dask_setup`)."""


class ExecutorError(ValueError):
    """An executor that cannot start (bad input: the message says what and how to fix it):
    options that do not go together, Dask distributed not installed, a scheduler file that
    does not exist, a scheduler that cannot be reached."""


def make_executor(name: str = "processes", jobs: int | None = None,
                  scheduler: str | None = None, scheduler_file=None):
    """The executor of the command line's --executor NAME, --jobs, --scheduler ADDRESS and
    --scheduler-file PATH (both only with dask, one or the other); `ExecutorError` for
    options that do not go together. Nothing starts until it is opened."""
    if name not in EXECUTORS:
        raise ExecutorError(f"--executor {name}: choose from {', '.join(EXECUTORS)}")
    if name != "dask":
        given = [flag for flag, value in (("--scheduler", scheduler),
                                          ("--scheduler-file", scheduler_file))
                 if value is not None]
        if given:
            raise ExecutorError(f"{given[0]} is a Dask cluster's: add --executor dask (or "
                                f"drop {given[0]} to run on this machine's processes)")
        return ProcessExecutor(jobs)
    return DaskExecutor(jobs, scheduler=scheduler, scheduler_file=scheduler_file)


def _check_jobs(jobs) -> int:
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    return jobs


class ProcessExecutor:
    """`jobs` worker processes on this machine (default `os.cpu_count()`), started for each
    `results` ('spawn' context: fresh interpreters, no state inherited from the caller), each
    building the model once and dying with this process (`campaign_workers`). One job, or
    one task, runs in this process."""

    name = "processes"

    def __init__(self, jobs: int | None = None):
        self.jobs = _check_jobs(jobs)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def describe(self) -> str:
        return f"{self.jobs} {'process' if self.jobs == 1 else 'worker processes'}"

    @contextlib.contextmanager
    def results(self, fn, tasks):
        tasks = list(tasks)
        workers = min(self.jobs, len(tasks))
        if workers <= 1:
            yield (fn(task) for task in tasks)
            return
        context = multiprocessing.get_context("spawn")
        with context.Pool(workers, initializer=init_worker, initargs=(os.getpid(),)) as pool:
            yield pool.imap_unordered(fn, tasks)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ExecutorError(f"--executor dask needs Dask distributed, which is not installed: "
                            f"{DASK_EXTRA} (make setup installs it)") from None
    return distributed


def worker_code_hash() -> str:
    """This process's generated-code hash (`generated.code_hash`), or "none (<why>)" if it
    has no usable generated code."""
    from rabbit_cbf.model.generated import code_hash

    try:
        return code_hash()
    except Exception as exc:  # (any reason is a refusal; the message says which)
        return f"none ({' '.join(str(exc).split())})"


def mismatch(worker: str, theirs: str, ours: str) -> GeneratedCodeMismatch:
    """The refusal of `worker` whose generated code hashes to `theirs`, not `ours`."""
    return GeneratedCodeMismatch(
        f"Dask worker {worker} runs other generated code than this client: its "
        f"librabbit_model.so sha256 is {theirs}, this client's {ours}; its walks would not "
        f"be this campaign's: build the same generated code on every worker (the same sources, "
        f"`make codegen`) or leave that worker out of the cluster")


def checked_call(fn, expected: str, task):
    """On a Dask worker: fn(task), after refusing (`mismatch`) to walk if this worker's
    generated code is not the client's (`expected`)."""
    theirs = worker_code_hash()
    if theirs != expected:
        try:
            from distributed import get_worker

            worker = get_worker().address
        except (ImportError, ValueError):
            worker = f"process {os.getpid()}"
        raise mismatch(worker, theirs, expected)
    return fn(task)


class DaskExecutor:
    """Dask distributed. With neither `scheduler` (an address, e.g. tcp://host:8786) nor
    `scheduler_file` (the JSON file `dask scheduler --scheduler-file` writes), opening it
    starts a `distributed.LocalCluster` of `jobs` worker processes (one thread each; default
    `os.cpu_count()`), closed with it; with one, it connects to that cluster's scheduler
    (within `connect_timeout` s, else `ExecutorError` naming the address) and uses its workers
    (`jobs` is not used). Either way every connected worker's generated code is checked
    against this process's (module docstring) before anything runs."""

    name = "dask"

    def __init__(self, jobs: int | None = None, *, scheduler: str | None = None,
                 scheduler_file=None, connect_timeout: float = CONNECT_TIMEOUT_S):
        if scheduler is not None and scheduler_file is not None:
            raise ExecutorError("--scheduler and --scheduler-file both name the scheduler: "
                                "give one of them")
        if scheduler is not None and not str(scheduler).strip():
            raise ExecutorError("--scheduler needs an address, e.g. tcp://host:8786")
        self.jobs = _check_jobs(jobs)
        self.scheduler = None if scheduler is None else str(scheduler).strip()
        self.scheduler_file = None if scheduler_file is None else Path(scheduler_file)
        self.connect_timeout = connect_timeout
        self.client = self.cluster = None
        self.expected: str | None = None
        self._depth = 0
        self._quiet = None

    def __enter__(self):
        if self._depth == 0:
            self._open()
        self._depth += 1
        return self

    def __exit__(self, *exc) -> bool:
        self._depth -= 1
        if self._depth == 0:
            self._close()
        return False

    def address(self) -> str | None:
        """The scheduler's address: --scheduler's, or the one in --scheduler-file
        (`ExecutorError` if the file is missing or is not a scheduler's); None for a local
        cluster."""
        if self.scheduler_file is None:
            return self.scheduler
        path = self.scheduler_file
        if not path.is_file():
            raise ExecutorError(f"--scheduler-file {path}: no such file; start the scheduler "
                                f"first (dask scheduler --scheduler-file {path}) or give the "
                                f"file it wrote")
        try:
            address = json.loads(path.read_text())["address"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ExecutorError(f"--scheduler-file {path} is not a Dask scheduler's file "
                                f"({type(exc).__name__}: {exc}); give the file `dask "
                                f"scheduler --scheduler-file` wrote") from None
        if not isinstance(address, str):
            raise ExecutorError(f"--scheduler-file {path}: its address is not a string")
        return address

    def _open(self) -> None:
        distributed = _distributed()
        address = self.address()
        self._quiet = _quiet()
        self._quiet.__enter__()  # until closed (`_close`)
        try:
            self._start(distributed, address)
        except BaseException:
            self._close()
            raise

    def _start(self, distributed, address) -> None:
        from rabbit_cbf.model.generated import code_hash

        self.expected = code_hash()  # this client's: missing or stale code is refused here
        if address is None:
            self.cluster = distributed.LocalCluster(
                n_workers=self.jobs, threads_per_worker=1, processes=True,
                dashboard_address=":0", silence_logs=logging.ERROR,
                preload=[WORKER_PRELOAD])
            self.client = distributed.Client(self.cluster)
        else:
            try:
                self.client = distributed.Client(address, timeout=self.connect_timeout)
            except Exception as exc:  # (refused, timed out, a bad address, not Dask's)
                reason = " ".join(str(exc).split())[:200] or type(exc).__name__
                if not isinstance(exc, (OSError, ValueError, asyncio.TimeoutError)):
                    reason = f"{type(exc).__name__}: {reason}; is it a Dask scheduler?"
                raise ExecutorError(f"cannot reach the Dask scheduler at {address} within "
                                    f"{self.connect_timeout:g} s ({reason}); start it (dask "
                                    f"scheduler) or check the address") from None
        self.check_workers()

    def check_workers(self) -> None:
        """Refuse (`mismatch`) a connected worker whose generated code is not this
        client's; `ExecutorError` if the workers cannot run rabbit_cbf at all."""
        try:
            hashes = self.client.run(worker_code_hash)
        except Exception as exc:
            raise ExecutorError(f"the Dask workers cannot run rabbit_cbf ({type(exc).__name__}: "
                                f"{exc}); install it on every worker ({DASK_EXTRA}) and build "
                                f"its generated code (make codegen)") from None
        for worker, theirs in sorted(hashes.items()):
            if theirs != self.expected:
                raise mismatch(worker, theirs, self.expected)

    def lost(self, exc: BaseException) -> str:
        """What a campaign says when Dask could not finish a walk."""
        what = ("a walk's worker died again and again (KilledWorker: out of memory, or a "
                "crash of the process), so Dask gave it up"
                if type(exc).__name__ == "KilledWorker" else
                "the walks were cancelled: the Dask scheduler went away (or cancelled them)")
        detail = " ".join(str(exc).split())[:200]
        return (f"{what} ({type(exc).__name__}{': ' + detail if detail else ''}); the "
                f"finished runs are kept: --resume once the cluster is healthy")

    def _close(self) -> None:
        client, cluster, quiet = self.client, self.cluster, self._quiet
        self.client = self.cluster = self._quiet = None
        try:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
        finally:
            if quiet is not None:
                quiet.__exit__(None, None, None)

    def workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def dashboard(self) -> str | None:
        """The Dask dashboard's address, if the scheduler serves one."""
        if "dashboard" not in self.client.scheduler_info().get("services", {}):
            return None
        return self.client.dashboard_link

    def describe(self) -> str:
        n = self.workers()
        where = (f"a local Dask cluster of {n} worker processes" if self.cluster is not None
                 else f"the Dask scheduler at {self.client.scheduler.address}, "
                      + (f"{n} worker{'' if n == 1 else 's'}" if n
                         else "no workers yet (the walks wait for them)"))
        dashboard = self.dashboard()
        return where + (f"; dashboard {dashboard}" if dashboard else "")

    @contextlib.contextmanager
    def results(self, fn, tasks):
        if self.client is None:
            raise RuntimeError("open the DaskExecutor first (with executor: ...)")
        distributed = _distributed()
        futures = self.client.map(functools.partial(checked_call, fn, self.expected),
                                  list(tasks), pure=False)

        def finished():
            for future in distributed.as_completed(futures):
                try:
                    result = future.result()
                except (distributed.KilledWorker, distributed.CancelledError) as exc:
                    # (Dask's own: a walk that killed its workers, or a scheduler gone)
                    raise ExecutorError(self.lost(exc)) from None
                yield result

        try:
            yield finished()
        finally:
            self.client.cancel(futures)


@contextlib.contextmanager
def _quiet():
    """Dask's own log lines in this process (a failed connection's retries, a lost
    scheduler's tracebacks, a cluster closing) kept from the console while the executor is
    open: what stops a campaign is said in one line (`ExecutorError`, `lost`)."""
    loggers = dask_loggers()
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)
