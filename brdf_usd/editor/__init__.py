"""The interactive editor of ``usdbrdf edit STAGE``: a local web page (see :mod:`.server`).

>>> from brdf_usd.editor import run_editor                      # doctest: +SKIP
>>> run_editor("shot.usda", material="/World/Looks/gold")       # doctest: +SKIP
"""

from __future__ import annotations

from .server import EditorServer, EditorSession, run_editor

__all__ = ["EditorServer", "EditorSession", "run_editor"]
