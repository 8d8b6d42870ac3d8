"""The interactive editor of ``usdbrdf edit STAGE``: a local web page over a stage's materials.

The domain (materials, states, previews, saves) is :mod:`.session`; the transport (server,
access checks, routes) is :mod:`.http`.

>>> from brdf_usd.editor import run_editor                      # doctest: +SKIP
>>> run_editor("shot.usda", material="/World/Looks/gold")       # doctest: +SKIP
"""

from __future__ import annotations

from .http import EditorServer, run_editor
from .session import EditorSession

__all__ = ["EditorServer", "EditorSession", "run_editor"]
