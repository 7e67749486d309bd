"""The failures climb-train reports as one line (torch-free, so the CLI can catch them before
importing the training stack)."""

from __future__ import annotations

import signal

from evaluation.interrupts import Terminated


class CheckpointError(RuntimeError):
    """A checkpoint cannot be resumed; the message names the file and what is wrong."""


class TrainInterrupted(Exception):
    """Ctrl-C or SIGTERM during a run, after the checkpoint was saved; the message says what was kept."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """128 + the signal: 130 for Ctrl-C, 143 for SIGTERM."""
    return 128 + (exc.signum if isinstance(exc, Terminated) else signal.SIGINT)
