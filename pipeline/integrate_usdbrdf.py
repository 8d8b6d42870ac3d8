"""Pyblish integrator: author the published state and fallbacks in the stage's edits layer."""

import pyblish.api


class IntegrateUsdBrdfStage(pyblish.api.ContextPlugin):
    """brdf:published:*, the measured shader, UsdPreviewSurface and OpenPBR; release the lock."""

    order = pyblish.api.IntegratorOrder
    label = "Integrate into the stage (usdbrdf)"

    def process(self, context):
        from brdf_usd.errors import ValidationError
        from brdf_usd.usd import publish

        ctx = context.data.get("usdbrdf")
        lock = context.data.pop("usdbrdfLock", None)
        try:
            if ctx is None:
                return
            missing = [i.path for i in ctx.items if i.table is None or i.mtlx is None]
            if missing:
                raise ValidationError(f"{ctx.stage_path}: not integrated, extraction failed "
                                      f"for {', '.join(missing)}")
            if context.data.get("usdbrdfPreviews", True):
                publish.previews(ctx)
            publish.integrate(ctx)
            context.data["usdbrdfReport"] = publish.report(ctx)
            if ctx.unresolved:
                raise ValidationError(f"{ctx.stage_path}: unresolved dependencies: "
                                      f"{', '.join(ctx.unresolved)}")
        finally:
            if lock is not None:
                lock.close()
