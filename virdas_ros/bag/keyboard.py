"""Space bar toggles pause in a terminal, for `virdas bag play` and the player node."""

from __future__ import annotations

import atexit
import os
import sys
import threading
from collections.abc import Callable


def keyboard_toggle(on_space: Callable[[], object]) -> bool:
    """Call ``on_space`` whenever the space key is pressed; returns False if stdin is no terminal.

    The terminal is put in cbreak mode (keys arrive unbuffered, Ctrl-C still works) and
    restored at exit.
    """
    try:
        if not sys.stdin.isatty():
            return False
        import termios
        import tty
    except (ImportError, AttributeError, ValueError):
        return False
    descriptor = sys.stdin.fileno()
    saved = termios.tcgetattr(descriptor)
    tty.setcbreak(descriptor)
    atexit.register(termios.tcsetattr, descriptor, termios.TCSADRAIN, saved)

    def read_keys() -> None:
        while True:
            try:
                key = os.read(descriptor, 1)
            except OSError:
                return
            if not key:
                return
            if key == b" ":
                on_space()

    threading.Thread(target=read_keys, name="keyboard", daemon=True).start()
    print("press space to pause or resume", file=sys.stderr)
    return True
