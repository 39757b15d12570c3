"""How a long-running process stops: SIGTERM and SIGINT as an event, bounded when orphaned.

:func:`stop_on_signals` turns SIGTERM and SIGINT into a ``threading.Event`` the
process's main loop watches, so it stops between two ticks and writes its
summary. A process started by an owner (``swarm sim``'s
:class:`~swarm.app.procs.Children`, which sets :data:`OWNER_ENV`) gets SIGTERM
from the kernel when the owner dies, SIGKILL included; then nobody is left to
SIGKILL it if its stop hangs, so once its parent is no longer the owner it stops
and gives itself :data:`ORPHAN_GRACE_S`: past that it writes every thread's
stack to its stderr (its log) and exits 1. What
it stored is durable by then (the agent's outbox, the ground's store), so
nothing acknowledged is lost. A process without an owner (a service, a
terminal) is stopped by whoever sent the signal, as before; one whose owner
is alive is stopped by the owner (which SIGKILLs what outlives its own wait).
"""

from __future__ import annotations

import faulthandler
import logging
import os
import signal
import threading
import time

__all__ = ["ORPHAN_GRACE_S", "OWNER_ENV", "stop_on_signals"]

log = logging.getLogger(__name__)

#: the environment variable that tells a child its owner's pid
OWNER_ENV = "FLOODSWARM_OWNER_PID"
#: how long an orphaned process may take to stop before it exits hard (a stop takes about
#: 1 s; an owner's own stop allows 30 s before SIGKILL)
ORPHAN_GRACE_S = 20.0


def stop_on_signals(
    name: str, *, grace_s: float = ORPHAN_GRACE_S, poll_s: float = 0.5
) -> threading.Event:
    """An event set by SIGTERM or SIGINT (logged with ``name``), for a process's main loop.

    When the process was started by an owner (:data:`OWNER_ENV`), a thread watches its
    parent every ``poll_s``: once the owner is gone the event is set (the kernel's death
    signal comes too, on Linux, often more than once: once per thread of the owner) and
    a stop that hangs past ``grace_s`` dumps every thread's stack to stderr and exits 1
    (:func:`faulthandler.dump_traceback_later`).
    """
    stop = threading.Event()

    def handler(signum: int, _frame: object) -> None:
        if not stop.is_set():
            log.info("%s: signal %d, stopping", name, signum)
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    # read once and not passed on: a process this one starts has another owner (or none)
    owner = os.environ.pop(OWNER_ENV, "")
    if owner.isdigit() and os.getppid() != int(owner):
        log.warning(
            "%s: started by pid %d, not its owner %s: not watching", name, os.getppid(), owner
        )
    elif owner.isdigit():

        def watch() -> None:
            while os.getppid() == int(owner):
                time.sleep(poll_s)
            log.warning(
                "%s: its owner (pid %s) is gone: stopping, and exiting hard if not stopped"
                " in %g s", name, owner, grace_s,
            )  # fmt: skip
            faulthandler.dump_traceback_later(grace_s, exit=True)
            stop.set()

        threading.Thread(target=watch, name="owner-watch", daemon=True).start()
    return stop
