"""Pyblish extractor that takes the stage's publish lock (held until the integrator has run)
and decides whether a new version is made (an unchanged stage makes none)."""

import contextlib
from typing import ClassVar

import pyblish.api


class ExtractUsdBrdfLock(pyblish.api.ContextPlugin):
    """Hold the stage's publish lock; plan the version (a staging folder, or none)."""

    order = pyblish.api.ExtractorOrder - 0.1
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]
    label = "Lock stage, plan version (usdbrdf)"

    def process(self, context):
        from brdf_usd.usd import publish, versions
        from brdf_usd.usd.lock import stage_lock

        session = context.data.get("usdbrdfSession")
        if session is None:
            return
        stack = contextlib.ExitStack()
        stack.enter_context(stage_lock(session.stage_path,
                                       context.data.get("usdbrdfWait", 120.0)))
        context.data["usdbrdfLock"] = stack
        try:
            new = publish.plan(session)
        except BaseException:
            context.data.pop("usdbrdfLock").close()
            raise
        if new:
            self.log.info("new version %s", versions.version_name(session.number))
        else:
            self.log.info("unchanged: %s stays current", session.version.name)
