"""Fault injection for the fault tests (on PYTHONPATH only in the tests that ask for it).

A Python process whose command line contains ``SILC_FAULT_EXIT_TARGET`` watches for the
file ``SILC_FAULT_EXIT_FILE``; the first such process to see it claims it (an atomic rename,
so a restarted process does not exit again) and exits at once with ``SILC_FAULT_EXIT_CODE``,
as a process that fails with an error would (no signal involved).
"""
import os
import threading
import time

_target = os.environ.get("SILC_FAULT_EXIT_TARGET", "")
_trigger = os.environ.get("SILC_FAULT_EXIT_FILE", "")


def _cmdline() -> str:
    try:
        with open("/proc/self/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _watch() -> None:
    while True:
        try:
            os.rename(_trigger, _trigger + ".claimed")
        except FileNotFoundError:
            time.sleep(0.02)
            continue
        os._exit(int(os.environ.get("SILC_FAULT_EXIT_CODE", "1")))


if _target and _trigger and _target in _cmdline():
    threading.Thread(target=_watch, daemon=True).start()
