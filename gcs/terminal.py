"""The keyboard: stdin in cbreak mode (keys arrive one by one, unechoed; Ctrl-C still interrupts).

rich has no input widget, so the screen reads raw keys here and hands them to gcs.keys.
"""

import os
import select
import sys
import termios
import tty
from contextlib import contextmanager
from typing import Iterator

ESC = "\x1b"


@contextmanager
def cbreak(stream=None) -> Iterator[bool]:
    """Put a terminal stdin into cbreak mode for the block; yields False when stdin is no terminal."""
    stream = stream or sys.stdin
    if not stream.isatty():
        yield False
        return
    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield True
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def split_keys(data: str) -> list[str]:
    """Keys in a chunk read from the terminal; an escape sequence ("\\x1b[A") stays one key.

    A lone ESC is the Escape key.
    """
    keys, i = [], 0
    while i < len(data):
        if data[i] == ESC and i + 1 < len(data) and data[i + 1] in "[O":
            j = i + 2
            while j < len(data) and not data[j].isalpha() and data[j] != "~":
                j += 1
            keys.append(data[i:j + 1])
            i = j + 1
        else:
            keys.append(data[i])
            i += 1
    return keys


def read_keys(fd: int) -> list[str] | None:
    """The keys waiting on fd (non-blocking; empty when none, None when the input has ended)."""
    ready, _, _ = select.select([fd], [], [], 0)
    if not ready:
        return []
    data = os.read(fd, 1024)
    if not data:
        return None
    return split_keys(data.decode("utf-8", errors="replace"))
