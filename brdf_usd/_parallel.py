"""The one lock around numba's parallel kernel launches (private).

Each parallel kernel already uses every core, and numba's fallback threading layer
(workqueue, the one numba picks without TBB or OpenMP) must not be entered from two threads at
once: the editor's server is threaded and publish validates and extracts two items at a time.
So every ``parallel=True`` kernel of the package is launched under :data:`LOCK`; serial work
around the launches still overlaps.
"""

from __future__ import annotations

import threading

#: Re-entrant: a pass may first build a cache with another kernel.
LOCK = threading.RLock()
