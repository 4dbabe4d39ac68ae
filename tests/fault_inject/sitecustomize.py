"""Fault injection for the fault tests (on PYTHONPATH only in the tests that ask for it).

``SILC_FAULT_EXIT`` lists ``MODULE=CODE`` pairs (comma-separated, e.g.
``silc_ros.ros.printer_node=1,silc_ros.ros.supervisor_node=70``) and ``SILC_FAULT_EXIT_DIR`` a
directory. A Python process whose command line runs ``MODULE`` (``-m MODULE``) watches for the file
``MODULE`` in that directory; the first such process to see it claims it (an atomic rename to
``MODULE.claimed``, so a restarted process does not exit again) and exits at once with ``CODE``, as a
process that fails with an error would (no signal involved).
"""
import os
import threading
import time

_dir = os.environ.get("SILC_FAULT_EXIT_DIR", "")


def _cmdline() -> list[str]:
    try:
        with open("/proc/self/cmdline", "rb") as f:
            return f.read().decode(errors="replace").split("\0")
    except OSError:
        return []


def _watch(trigger: str, code: int) -> None:
    while True:
        try:
            os.rename(trigger, trigger + ".claimed")
        except FileNotFoundError:
            time.sleep(0.02)
            continue
        os._exit(code)


def _start() -> None:
    words = _cmdline()
    for pair in filter(None, os.environ.get("SILC_FAULT_EXIT", "").split(",")):
        module, _, code = pair.partition("=")
        if _dir and any(a == "-m" and b == module for a, b in zip(words, words[1:])):
            threading.Thread(target=_watch, args=(os.path.join(_dir, module), int(code)), daemon=True).start()


_start()
