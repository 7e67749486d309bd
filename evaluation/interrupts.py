"""Ctrl-C and SIGTERM for the CLIs: where an interrupt may land, and where it must not.

Standard library only, like `evaluation.run_folder`, which uses it.

An interrupt raised at an arbitrary bytecode is not always an interrupt by the time it reaches
the CLI: inside numba's compiler (llvmlite's ctypes callbacks swallow it and the cache save that
follows fails with a RuntimeError) or inside torch's zip writer (a corrupt-file RuntimeError) it
comes out as a crash with exit status 1. So the long loops of `climb-eval` and `climb-train` take
interrupts at safe points:

``interrupts_at_safe_points()``
    A context manager yielding ``check()``. Inside it the first SIGINT or SIGTERM is only noted;
    ``check()``, called by the loop between steps, raises it (`KeyboardInterrupt`, or `Terminated`
    for SIGTERM). A second signal raises at once: a user who presses Ctrl-C twice means now. A
    signal noted but never checked is raised when the block ends, so none is lost.
``signals_held()``
    Holds SIGINT and SIGTERM back for a block that an exception must not cut in two (renames that
    belong together, a serialiser), then delivers the first under the handler the caller had.
``Terminated``
    SIGTERM as a `KeyboardInterrupt` subclass, so `finally` blocks unwind as for Ctrl-C;
    ``.signum`` keeps the signal.

Handlers are Python-level: a signal mask would cover the main thread alone, while a
process-directed signal taken by another thread (numba's, torch's) still runs Python's handler in
the main thread. Off the main thread every context here does nothing, and a signal the process
was started ignoring (nohup, a background job) stays ignored.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so the program unwinds as for Ctrl-C."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(f"terminated by signal {signum}")
        self.signum = signum


def raise_for(signum: int, frame: FrameType | None = None) -> None:
    """The exception a signal stands for: KeyboardInterrupt for SIGINT, Terminated otherwise."""
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _on_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _take(handler: Callable[[int, FrameType | None], None]) -> dict[int, object]:
    """Put `handler` on each signal a caller has not chosen to ignore (nohup, a background job):
    {signal: its previous handler}."""
    return {s: signal.signal(s, handler) for s in SIGNALS if signal.getsignal(s) is not signal.SIG_IGN}


def _restore(previous: dict[int, object]) -> None:
    for s, handler in previous.items():
        signal.signal(s, handler if handler is not None else signal.SIG_DFL)  # type: ignore[arg-type]


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block ends, then deliver the first under the handler
    the caller had (module docstring)."""
    if not _on_main_thread():
        yield
        return
    held: list[int] = []
    previous = _take(lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        _restore(previous)
        if held:
            signal.raise_signal(held[0])


@contextlib.contextmanager
def interrupts_at_safe_points() -> Iterator[Callable[[], None]]:
    """Note the first SIGINT/SIGTERM and raise it at the next ``check()`` (module docstring)."""
    noted: list[int] = []

    def check() -> None:
        if noted:
            raise_for(noted.pop())

    if not _on_main_thread():
        yield check
        return

    def note(signum: int, frame: FrameType | None) -> None:
        if noted:
            raise_for(signum, frame)
        noted.append(signum)

    previous = _take(note)
    try:
        yield check
    finally:
        _restore(previous)
    check()
