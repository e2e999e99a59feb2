"""When progress bars are drawn: only on a terminal, and never with ``--quiet``.

A bar in a redirected log is a stream of carriage-return lines; tqdm's ``disable=None``
draws it only where its stream is a terminal. ``--quiet`` turns every bar off, in this process
and the processes it starts (the flag travels in the environment).
"""

from __future__ import annotations

import os

_ENV = "SIDESLIP_QUIET"


def set_quiet(quiet: bool) -> None:
    """Turn every progress bar off (``quiet``) or back to terminal-only."""
    if quiet:
        os.environ[_ENV] = "1"
    else:
        os.environ.pop(_ENV, None)


def bar_disable(wanted: bool = True) -> bool | None:
    """tqdm's ``disable`` for a bar the caller ``wanted``: True (no bar) where it is not
    wanted or ``--quiet`` was given, else None (a bar only where the stream is a terminal)."""
    return True if not wanted or os.environ.get(_ENV) == "1" else None
