"""Progress bars: one home for every long loop (fits, publish, library builds, previews).

A tqdm bar on stderr when stderr is a terminal (or when asked), nothing otherwise; the CLI's
``--quiet`` turns every bar off through :func:`set_enabled`.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable

_enabled: bool | None = None  # None: on when stderr is a terminal
#: Seconds before a bar shows: work that ends sooner prints none.
DELAY = 2.0


def set_enabled(enabled: bool | None) -> None:
    """Force bars on (True) or off (False), or back to "on a terminal" (None)."""
    global _enabled
    _enabled = enabled


def progress(iterable: Iterable, total: int | None = None, desc: str = "",
             enabled: bool | None = None) -> Iterable:
    """``iterable`` wrapped in a progress bar when bars are on, else ``iterable`` itself.

    ``enabled`` overrides the global switch for one loop (None: follow it).
    """
    on = enabled if enabled is not None else _enabled
    if on is None:
        on = sys.stderr.isatty()
    if not on:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, leave=False, file=sys.stderr, delay=DELAY)


class _Silent:
    """What :func:`bar` gives when bars are off: the same calls, doing nothing."""

    def update(self, n: float = 1) -> None:
        pass

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def bar(total: float | None = None, desc: str = "", unit: str = "it",
        enabled: bool | None = None):
    """A bar to advance by hand (``.update(n)``, ``.set_postfix_str(text)``, a context
    manager), with tqdm's rate and time estimate when ``total`` is known; a silent stand-in
    when bars are off (:func:`progress`'s rule)."""
    on = enabled if enabled is not None else _enabled
    if on is None:
        on = sys.stderr.isatty()
    if not on:
        return _Silent()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr, delay=DELAY)
