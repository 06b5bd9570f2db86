"""Ctrl-C and SIGTERM held off while the store talks to its database.

Python raises KeyboardInterrupt at whatever bytecode the main thread is on
when SIGINT arrives. Inside SQLAlchemy's connection pool or transaction
bookkeeping that can leave a connection checked out with its transaction
open: on SQLite it keeps the write lock, so the run's last write (marking it
'interrupted') waits out the busy timeout, fails, and the run stays
'running'. The CI once caught exactly that. So every store transaction runs
with the two signals held; one that arrives meanwhile is delivered again,
to the handler that was there before, as soon as the transaction has ended
(committed or rolled back). A transaction is milliseconds, so a user never
notices the wait.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

SIGNALS = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None)


@contextmanager
def interrupts_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block, then deliver any that came (once each, in arrival order).

    Outside the main thread (where Python cannot set handlers, and where
    signals are never delivered) this does nothing. Nested blocks work: the
    inner one hands a held signal to the outer one's holder.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []

    def hold(signum, _frame):
        if signum not in came:
            came.append(signum)

    previous = {}
    try:
        for s in SIGNALS:
            previous[s] = signal.signal(s, hold)
        yield
    finally:
        for s, handler in previous.items():
            # None: a handler installed from C, which Python cannot reinstate; the default stands in.
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in came:
            signal.raise_signal(s)
