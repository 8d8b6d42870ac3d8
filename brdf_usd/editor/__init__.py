"""The interactive editor of ``usdbrdf edit STAGE``: a local web page over a stage's materials.

The domain: materials, saves and publishes (:mod:`.session`), on previews and checks
(:mod:`.previews`) of request states, checked in :mod:`.state`; the transport: access checks and
routes (:mod:`.http`), served by :mod:`.server`; previews and publishes run in child processes
(:mod:`.render_worker`, :mod:`.publish_worker`).

>>> from brdf_usd.editor import run_editor                      # doctest: +SKIP
>>> run_editor("shot.usda", material="/World/Looks/gold")       # doctest: +SKIP
"""

from __future__ import annotations

from .server import EditorServer, run_editor
from .session import EditorSession

__all__ = ["EditorServer", "EditorSession", "run_editor"]
