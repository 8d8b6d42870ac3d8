"""Pyblish collector: one ``usdbrdf.material`` instance per measured material of a stage.

The stage comes from ``context.data["usdbrdfStage"]``, else ``context.data["currentFile"]``
(what a host integration sets), else ``$USDBRDF_STAGE``; the output folder from
``context.data["usdbrdfOut"]`` (or ``$USDBRDF_OUT``; default ``published/`` beside it).
Instances carry plain data (names, paths, flags); the publish in flight lives in
``context.data["usdbrdfSession"]``.
"""

import os
from typing import ClassVar

import pyblish.api


class CollectUsdBrdfMaterials(pyblish.api.ContextPlugin):
    """Open the stage and collect its measured materials, fits, edits and edited parameters."""

    order = pyblish.api.CollectorOrder
    label = "Collect measured materials (usdbrdf)"
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]

    def process(self, context):
        from brdf_usd.errors import StageError
        from brdf_usd.usd import publish

        stage = (context.data.get("usdbrdfStage") or context.data.get("currentFile")
                 or os.environ.get("USDBRDF_STAGE"))
        if not stage:
            raise StageError("usdbrdf: no stage to publish; set context.data['usdbrdfStage'] "
                             "(or 'currentFile') or $USDBRDF_STAGE")
        out = context.data.get("usdbrdfOut") or os.environ.get("USDBRDF_OUT") or None
        session = publish.collect(stage, out,
                                  with_previews=bool(context.data.get("usdbrdfPreviews", True)),
                                  emit=tuple(context.data.get("usdbrdfEmit", ())))
        context.data["usdbrdfSession"] = session
        context.data["usdbrdfStage"] = str(session.stage_path)
        for item in session.items:
            instance = context.create_instance(item.name, family="usdbrdf.material")
            instance.data.update({
                "families": ["usdbrdf.material"], "label": item.path,
                "primPath": item.path, "stagePath": str(session.stage_path),
                "publishDir": str(session.out), "edited": item.edited, "model": item.model,
                "sourceSha256": item.sha256, "representations": [],
            })
            self.log.info("collected %s (%s)", item.path,
                          "edited" if item.edited else "unedited")
