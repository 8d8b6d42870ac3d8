"""Pyblish collector: one ``usdbrdf.material`` instance per measured material of a stage.

The stage comes from ``context.data["usdbrdfStage"]`` (or ``$USDBRDF_STAGE``), the output folder
from ``context.data["usdbrdfOut"]`` (or ``$USDBRDF_OUT``; default ``published/`` beside it).
"""

import os

import pyblish.api


class CollectUsdBrdfMaterials(pyblish.api.ContextPlugin):
    """Open the stage and collect its measured materials, fits, edits and edited parameters."""

    order = pyblish.api.CollectorOrder
    label = "Collect measured materials (usdbrdf)"

    def process(self, context):
        from brdf_usd.errors import StageError
        from brdf_usd.usd import publish

        stage = context.data.get("usdbrdfStage") or os.environ.get("USDBRDF_STAGE")
        if not stage:
            raise StageError("usdbrdf: no stage to publish; set context.data['usdbrdfStage'] "
                             "or $USDBRDF_STAGE")
        out = context.data.get("usdbrdfOut") or os.environ.get("USDBRDF_OUT") or None
        ctx = publish.collect(stage, out)
        context.data["usdbrdf"] = ctx
        for item in ctx.items:
            instance = context.create_instance(item.name, family="usdbrdf.material")
            instance.data["families"] = ["usdbrdf.material"]
            instance.data["usdbrdfItem"] = item
            instance.data["primPath"] = item.path
            self.log.info("collected %s (%s)", item.path,
                          "edited" if item.edited else "unedited")
