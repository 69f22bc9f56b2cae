"""A campaign's worker processes (`campaign.run_campaign` with jobs > 1): they leave Ctrl-C to
the campaign, and die with it: each asks the kernel for SIGKILL when its parent dies (Linux
`prctl(PR_SET_PDEATHSIG)`), and checks before every walk that its parent is alive
(`exit_if_orphaned`). The worker processes of a local Dask cluster (`executors.DaskExecutor`)
do the same from `dask_setup`, the preload Dask runs in each of them."""

import logging
import os
import signal
import sys

PR_SET_PDEATHSIG = 1
"""Linux prctl(2) option: the signal the kernel sends a process when its parent dies."""
_PARENT: dict = {}
"""In a worker process: {"pid": the campaign's process id}."""


def init_worker(parent_pid: int) -> None:
    """Worker initializer. Ctrl-C reaches the whole process group; only the parent handles it
    (it writes the partial record and terminates the workers), so workers ignore it. A worker
    dies with the campaign: the kernel sends it SIGKILL when its parent dies (Linux; elsewhere
    `campaign._run_task` checks before every walk), and it exits now if the parent is already
    gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _PARENT["pid"] = parent_pid
    _die_with_parent()
    exit_if_orphaned()


def dask_setup(worker=None) -> None:
    """Dask's preload hook, run in each worker process of a campaign's local cluster (the
    process its nanny started; again when a lost worker is restarted): Ctrl-C is the
    campaign's (it stops the cluster; without this every worker would print its own
    traceback), and the worker dies with the campaign's process. Its Dask log lines are
    silenced below CRITICAL: on Ctrl-C a worker's heartbeat may find the scheduler gone
    before its nanny stops it, and log a traceback (seen in CI). What a walk raises comes
    back through its future, and what stops the campaign is said there, in one line."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for logger in dask_loggers():
        logger.setLevel(logging.CRITICAL)
    _die_with_parent()


def dask_loggers() -> list[logging.Logger]:
    """Dask distributed's loggers in this process, each by name: Dask sets some of their
    levels itself, so silencing "distributed" alone is not enough."""
    names = ["distributed", *(name for name in logging.root.manager.loggerDict
                              if name.startswith("distributed."))]
    return [logging.getLogger(name) for name in names]


def _die_with_parent() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux prctl); False where
    that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        ulong = ctypes.c_ulong  # prctl(2) reads its variadic arguments as unsigned long
        return libc.prctl(PR_SET_PDEATHSIG, ulong(signal.SIGKILL), ulong(0), ulong(0),
                          ulong(0)) == 0
    except (OSError, AttributeError):
        return False


def exit_if_orphaned() -> None:
    """In a worker: exit at once if the campaign that started it is gone (its parent process
    is no longer the campaign's: it was re-parented)."""
    parent = _PARENT.get("pid")
    if parent is not None and os.getppid() != parent:
        os._exit(1)
