"""Helpers for tests that kill real pamtune processes."""
from __future__ import annotations

import signal
import subprocess
import time
from typing import Callable

import pytest


def sigkill_when(proc: subprocess.Popen, ready: Callable[[], bool], what: str, timeout_s: float = 120.0,
                 poll_s: float = 0.02) -> None:
    """Wait until ``ready()`` is true, then SIGKILL ``proc`` and reap it.

    Fails the test clearly if the process ends before it could be killed or is not ready within
    ``timeout_s``; never leaves the process running.
    """
    deadline = time.monotonic() + timeout_s
    try:
        while not ready():
            if proc.poll() is not None:
                err = proc.stderr.read() if proc.stderr else b""
                err = err.decode(errors="replace") if isinstance(err, bytes) else str(err)
                pytest.fail(f"{what} ended before it could be killed (exit {proc.returncode}): {err[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"{what} was not ready to be killed within {timeout_s:.0f} s")
            time.sleep(poll_s)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
