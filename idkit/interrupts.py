"""Ctrl-C and SIGTERM deferred while the main thread waits on worker processes.

The command-line interface turns SIGTERM into :class:`~idkit.errors.Terminated`
(and Ctrl-C is :class:`KeyboardInterrupt`).  Raised at an arbitrary bytecode,
such an exception can land inside ``threading.Condition.wait`` of a
:mod:`multiprocessing` pool, between acquiring and releasing a lock: the pool's
helper threads then wait forever (or the clean-up fails with ``release
unlocked lock``).  :func:`deferred_interrupts` replaces both handlers, for the
duration of a ``with`` block, by one that only records the signal; the block
waits with short timeouts, stops its workers when :attr:`Deferred.pending` is
set, and on leaving the block the previous handler is put back and run (so the
same exception is raised, after the clean-up, outside any lock).
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
from typing import Any, Iterator

__all__ = ["Deferred", "deferred_interrupts", "stop_processes", "run_child_group", "kill_child_groups",
           "die_on_sigterm"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Deferred:
    """Signals received while deferred (first one first)."""

    def __init__(self) -> None:
        self.received: list[int] = []

    @property
    def pending(self) -> bool:
        """Whether SIGINT or SIGTERM arrived in the block."""
        return bool(self.received)

    def _record(self, signum: int, frame: Any) -> None:
        self.received.append(signum)


def _deliver(signum: int, previous: Any) -> None:
    """Run the handler that was replaced, as the signal would have (raises its exception)."""
    if callable(previous):
        previous(signum, None)
    elif previous == signal.SIG_DFL:
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        os.kill(os.getpid(), signum)  # default action (the handler is restored already)


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[Deferred]:
    """Within the block SIGINT/SIGTERM only set :attr:`Deferred.pending`; on leaving, the first is delivered.

    Outside the main thread (where handlers cannot be set) the block runs with
    signals untouched and ``pending`` stays false.  A signal whose handler is
    ``SIG_IGN`` stays ignored.
    """
    state = Deferred()
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for s in _SIGNALS:
            if signal.getsignal(s) != signal.SIG_IGN:
                previous[s] = signal.signal(s, state._record)
    try:
        yield state
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    if state.received:
        s = state.received[0]
        _deliver(s, previous.get(s, signal.SIG_DFL))


def stop_processes(procs: list[Any], timeout: float = 3.0) -> None:
    """SIGTERM each live :class:`multiprocessing.Process` of ``procs``, then SIGKILL what is left after ``timeout``."""
    for p in procs:
        try:
            if p.is_alive():
                p.terminate()
        except (OSError, ValueError, AssertionError):
            pass
    for p in procs:
        try:
            p.join(timeout)
            if p.is_alive():
                p.kill()
                p.join(timeout)
        except (OSError, ValueError, AssertionError):
            pass


# process groups of the children started by run_child_group and still running (compilers: cc -> cc1, as, ld)
_LIVE_GROUPS: set[int] = set()


def kill_child_groups() -> None:
    """SIGKILL every process group started by :func:`run_child_group` that is still running."""
    for pgid in list(_LIVE_GROUPS):
        with contextlib.suppress(OSError):
            os.killpg(pgid, signal.SIGKILL)
        _LIVE_GROUPS.discard(pgid)


def run_child_group(argv: list[str], *, cwd: str | os.PathLike[str], env: dict[str, str]
                    ) -> subprocess.CompletedProcess[str]:
    """Run ``argv`` in a process group of its own and end the whole group with the caller.

    A compiler driver (``cc``) starts ``cc1``, ``as`` and ``ld`` as its own children: killing only the
    driver, as :func:`subprocess.run` does on an exception, leaves them running after idkit has exited.
    Here any exception while waiting (Ctrl-C, SIGTERM turned into
    :class:`~idkit.errors.Terminated`) kills the group first; a forked worker that dies on SIGTERM
    does the same through :func:`die_on_sigterm`.

    Parameters
    ----------
    argv : list of str
        The command.
    cwd : path-like
        Its working folder.
    env : dict
        Its environment.

    Returns
    -------
    subprocess.CompletedProcess
        With text ``stdout`` and ``stderr``.
    """
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)
    _LIVE_GROUPS.add(proc.pid)  # start_new_session: the child's pid is its group's id
    try:
        out, err = proc.communicate()
    except BaseException:
        kill_child_groups()
        with contextlib.suppress(Exception):
            proc.wait(timeout=5)
        raise
    finally:
        _LIVE_GROUPS.discard(proc.pid)
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def _exit_on_sigterm(signum: int, frame: Any) -> None:
    kill_child_groups()
    os._exit(128 + signum)


def die_on_sigterm() -> None:
    """In a forked worker: on SIGTERM end the child groups of :func:`run_child_group`, then exit at once."""
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
