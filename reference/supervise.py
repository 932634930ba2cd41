"""Running another program so that it cannot hurt the run: its whole process tree ends with it, its wall
time is bounded on every exit path, and its output cannot fill the memory.

A tracer is judged when the process the suite started exits, not when its pipes close (a background child
may hold them for ever). Then everything it left behind is killed: its process group, the descendants that
left the group for a session of their own (found by a token in their environment, which children inherit),
and, on Linux, the orphans that the suite, as a child subreaper, adopted (reaped here). The same happens
on a timeout, on Ctrl-C and when the suite itself fails with an exception. Standard output is discarded; only the last STDERR_TAIL bytes of
standard error are kept.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

STDERR_TAIL = 64 * 1024  # bytes of a program's stderr kept
TOKEN_VAR = "WHITTED_SUITE_RUN"  # set in the environment of every program run here
MAX_TIMEOUT = 7 * 24 * 3600.0  # a week: beyond it a timeout is no bound
_PR_SET_CHILD_SUBREAPER = 36
_subreaper = None


def _become_subreaper() -> bool:
    """Orphaned descendants are re-parented to this process rather than to init (Linux 3.4+)."""
    global _subreaper
    if _subreaper is None:
        _subreaper = False
        if sys.platform.startswith("linux"):
            try:
                libc = ctypes.CDLL(None, use_errno=True)
                _subreaper = libc.prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
            except (OSError, AttributeError):
                pass
    return _subreaper


def _tagged(token: str) -> list[int]:
    """Live processes of this user whose environment carries ``token``."""
    pids, me, needle = [], os.getpid(), f"{TOKEN_VAR}={token}".encode()
    try:
        entries = os.listdir("/proc")
    except OSError:
        return pids
    for e in entries:
        if not e.isdigit() or int(e) == me:
            continue
        try:
            with open(f"/proc/{e}/environ", "rb") as f:
                if needle in f.read().split(b"\0"):
                    pids.append(int(e))
        except OSError:
            continue
    return pids


def _kill_tree(pgid: int, token: str) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    for _ in range(3):  # a process may fork while we look; a few passes catch its children
        pids = _tagged(token)
        if not pids:
            break
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for pid in pids:  # adopted orphans are ours to reap
            try:
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                pass


@dataclass
class Result:
    returncode: int | None  # None: timed out
    stderr: str  # its last STDERR_TAIL bytes, control characters replaced
    seconds: float


class _Tail:
    """Reads a pipe to its end in a thread, keeping only the last ``size`` bytes."""

    def __init__(self, pipe, size: int):
        self.pipe, self.size, self.buf = pipe, size, bytearray()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            while chunk := self.pipe.read1(65536) if hasattr(self.pipe, "read1") else self.pipe.read(65536):
                self.buf += chunk
                if len(self.buf) > 2 * self.size:
                    del self.buf[:-self.size]
        except (OSError, ValueError):
            pass

    def text(self, wait: float) -> str:
        self.thread.join(wait)
        return clean(bytes(self.buf[-self.size:]).decode("utf-8", "replace"))


def pid_alive(pid: int) -> bool:
    """Is a process of this id running (one of another user's counts)? For sweeping what dead runs left."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean(text: str) -> str:
    """Text another program wrote, safe to show: its control characters (ESC, BEL, NUL ...; newline and tab
    stay) become U+FFFD."""
    return "".join(c if c in "\n\t" or (c >= " " and c != "\x7f" and not 0x80 <= ord(c) < 0xa0) else "\ufffd"
                   for c in text)


def run(cmd: str, timeout: float, cwd: Path | None = None) -> Result:
    """Runs ``cmd`` through /bin/sh; returns when the shell exits or ``timeout`` seconds have passed,
    having killed everything it started either way (and on any exception, Ctrl-C included)."""
    _become_subreaper()
    token = uuid.uuid4().hex
    t0 = time.perf_counter()
    # Ctrl-C between the fork and the moment the kill below is armed would leave the child running: it is
    # held back until then (in the main thread, where Python delivers it) and raised inside the try.
    held: list[int] = []
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, lambda *_: held.append(1)) if main else None
    try:
        proc = subprocess.Popen(cmd, shell=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, start_new_session=True, cwd=cwd,
                                env={**os.environ, TOKEN_VAR: token})
        tail = _Tail(proc.stderr, STDERR_TAIL)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    code = None
    try:
        if held:
            raise KeyboardInterrupt
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pass
    finally:
        _kill_tree(proc.pid, token)
        try:
            proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            pass
        # The reader thread ends at the pipe's end; the pipe is not closed here, as closing a file another
        # thread reads waits for that read.
        err = tail.text(wait=0.5)
    return Result(code, err, time.perf_counter() - t0)
