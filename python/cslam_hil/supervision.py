"""Supervised asyncio work: the one implementation the boat daemon, the fleet link and the
fusion node share, so that no task of theirs is ever lost in silence.

A long-running task (a sensor's reader, the tick, the link's poller, the fusion loop) runs
under :meth:`Supervisor.run`: an exception it did not handle goes to the owner's
``on_failure`` with the task's name (the owner says it on its outputs and counts it in
``/health``), and the task starts again after a pause that doubles up to ``max_pause_s``
while it keeps failing; a task that ran ``reset_after_s`` before failing starts again after
the first pause (a fault a day is not a loop to slow down). A callback the event loop runs
for each event (a datagram received) is wrapped by :meth:`Supervisor.call`: its exception
is reported the same way, and the next event is handled as usual.

Without it, an exception ends an ``asyncio`` task unseen until someone awaits it (often only
at shutdown), and one raised in a protocol callback goes to the loop's exception handler,
which prints a traceback nobody reads on a boat and counts nothing.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from typing import ParamSpec

__all__ = ["FailureHandler", "Supervisor", "failure_text"]

FailureHandler = Callable[[str, Exception], None]
_P = ParamSpec("_P")


def failure_text(task: str, exc: BaseException) -> str:
    """``"<task> restarted: <Type>: <message> at <file>:<line>"``, the innermost frame: what
    an operator reads in STATUSTEXT, on stderr and in ``/log``."""
    tb = exc.__traceback__
    where = ""
    while tb is not None:
        where = f" at {tb.tb_frame.f_code.co_filename.rsplit('/', 1)[-1]}:{tb.tb_lineno}"
        tb = tb.tb_next
    return f"{task} restarted: {type(exc).__name__}: {exc}{where}"


class Supervisor:
    """Runs named work, reporting and restarting it after an unexpected exception.

    ``on_failure(name, exc)`` hears of every failure (None: only counted in
    :attr:`restarts`); ``stopped()`` True means the owner is shutting down, when a failure
    is neither reported nor restarted (closing our own ports is no fault).
    """

    def __init__(
        self,
        on_failure: FailureHandler | None = None,
        *,
        stopped: Callable[[], bool] | None = None,
        first_pause_s: float = 0.1,
        max_pause_s: float = 5.0,
        reset_after_s: float = 30.0,
    ) -> None:
        if not 0 < first_pause_s <= max_pause_s:
            raise ValueError("pauses must satisfy 0 < first_pause_s <= max_pause_s")
        self.on_failure = on_failure
        self._stopped = stopped or (lambda: False)
        self.first_pause_s = first_pause_s
        self.max_pause_s = max_pause_s
        self.reset_after_s = reset_after_s
        self.restarts: dict[str, int] = {}
        """Failures so far, by task name."""

    def _failed(self, name: str, exc: Exception) -> None:
        self.restarts[name] = self.restarts.get(name, 0) + 1
        if self.on_failure is not None:
            self.on_failure(name, exc)

    async def run(self, name: str, work: Callable[[], Awaitable[None]]) -> None:
        """Await ``work()`` until it returns, starting it again after each exception."""
        loop = asyncio.get_running_loop()
        pause = self.first_pause_s
        while not self._stopped():
            started = loop.time()
            try:
                await work()
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                if self._stopped():
                    return
                if loop.time() - started > self.reset_after_s:
                    pause = self.first_pause_s
                self._failed(name, exc)
            await asyncio.sleep(pause)
            pause = min(2 * pause, self.max_pause_s)

    def spawn(self, name: str, work: Callable[[], Awaitable[None]]) -> asyncio.Task[None]:
        """:meth:`run` as a task named ``name``."""
        return asyncio.create_task(self.run(name, work), name=name)

    def call(self, name: str, fn: Callable[_P, None], *args: _P.args, **kwargs: _P.kwargs) -> None:
        """``fn(*args, **kwargs)``, an exception reported under ``name`` instead of raised."""
        try:
            fn(*args, **kwargs)
        except Exception as exc:
            if not self._stopped():
                self._failed(name, exc)
