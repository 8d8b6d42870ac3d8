"""Pyblish extractors: take the stage's publish lock, then regenerate each edited table and
its MaterialX sidecar (content-addressed, atomic; the source is never touched)."""

import contextlib
from typing import ClassVar

import pyblish.api


class ExtractUsdBrdfLock(pyblish.api.ContextPlugin):
    """Hold the stage's publish lock until the integrator has run."""

    order = pyblish.api.ExtractorOrder - 0.1
    label = "Lock stage (usdbrdf)"

    def process(self, context):
        from brdf_usd.usd import publish
        from brdf_usd.usd.lock import stage_lock

        ctx = context.data.get("usdbrdf")
        if ctx is None:
            return
        stack = contextlib.ExitStack()
        stack.enter_context(stage_lock(ctx.stage_path, context.data.get("usdbrdfWait", 120.0)))
        context.data["usdbrdfLock"] = stack
        ctx.out.mkdir(parents=True, exist_ok=True)
        publish.clean_partial(ctx.out)


class ExtractUsdBrdfTable(pyblish.api.InstancePlugin):
    """Write the edited table and the MaterialX fallback of one material."""

    order = pyblish.api.ExtractorOrder
    families: ClassVar[list[str]] = ["usdbrdf.material"]
    label = "Extract edited table (usdbrdf)"

    def process(self, instance):
        from brdf_usd.usd import publish

        ctx = instance.context.data["usdbrdf"]
        item = instance.data["usdbrdfItem"]
        publish.extract_item(item, ctx.out)
        for path in item.written:
            self.log.info("wrote %s", path)
