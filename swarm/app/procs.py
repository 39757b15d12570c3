"""Child processes that die with their owner: spawn, stop in order, reap, and signals.

Every child runs in a session (and process group) of its own, so a terminal's
Ctrl-C reaches only the owner, which stops the children in the order it
chooses (the ground and the world last, so that they write their summaries).
On Linux each child also asks the kernel for SIGTERM when its owner dies
(``PR_SET_PDEATHSIG``), so not even a SIGKILL of the owner leaves one behind.
:func:`signals_as_interrupt` turns SIGTERM and SIGHUP into the owner's
``KeyboardInterrupt``, so its ``finally`` blocks run as on Ctrl-C.
Each child is told its owner's pid (:data:`swarm.lifecycle.OWNER_ENV`): one
orphaned by a SIGKILL of the owner bounds its own stop
(:func:`swarm.lifecycle.stop_on_signals`), as nobody is left to SIGKILL it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from swarm.lifecycle import OWNER_ENV

__all__ = ["Children", "signals_as_interrupt"]

_PR_SET_PDEATHSIG = 1


def _death_signal_setup() -> Callable[[], None] | None:
    """A ``preexec_fn`` that asks for SIGTERM when the parent dies (Linux), or None."""
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # not Linux: sessions and the owner's stop must do
        return None
    parent = os.getpid()

    def setup() -> None:
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
        if os.getppid() != parent:  # the owner died between fork and prctl
            os._exit(1)

    return setup


class Children:
    """The owner's child processes by name, each with its stdout and stderr in ``log_dir``."""

    def __init__(self, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.log_dir = log_dir
        self.env = env
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._setup = _death_signal_setup()

    def spawn(self, name: str, cmd: Sequence[str]) -> subprocess.Popen[bytes]:
        """Start ``cmd`` as ``name``; stdout to ``NAME.out``, stderr to ``NAME.log``."""
        env = {**(os.environ if self.env is None else self.env), OWNER_ENV: str(os.getpid())}
        with (
            (self.log_dir / f"{name}.out").open("wb") as out,
            (self.log_dir / f"{name}.log").open("wb") as err,
        ):
            proc = subprocess.Popen(
                list(cmd), stdout=out, stderr=err, env=env, start_new_session=True,
                preexec_fn=self._setup,
            )  # fmt: skip
        self.procs[name] = proc
        return proc

    def out(self, name: str) -> Path:
        return self.log_dir / f"{name}.out"

    def log(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def running(self, name: str) -> bool:
        p = self.procs.get(name)
        return p is not None and p.poll() is None

    def returncode(self, name: str) -> int | None:
        p = self.procs.get(name)
        return None if p is None else p.poll()

    def signal(self, name: str, sig: int) -> None:
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(sig)

    def stop(self, names: Sequence[str], timeout: float = 30.0) -> None:
        """SIGTERM to each of ``names`` that runs, then wait; SIGKILL what outlives ``timeout``."""
        for n in names:
            self.signal(n, signal.SIGTERM)
        for n in names:
            p = self.procs.get(n)
            if p is None:
                continue
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def kill_all(self) -> None:
        """SIGKILL every child's process group that is left (its own children too); reap."""
        for p in self.procs.values():
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            else:  # the child is gone; a grandchild may still hold its group
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGKILL)


@contextlib.contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """SIGTERM and SIGHUP raise ``KeyboardInterrupt`` in the main thread while inside."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
