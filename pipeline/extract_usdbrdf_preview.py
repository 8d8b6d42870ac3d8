"""Pyblish extractor of one material's preview image, reused from the preview cache when its
table, name and preview version were rendered before."""

from typing import ClassVar

import pyblish.api


class ExtractUsdBrdfPreview(pyblish.api.InstancePlugin):
    """Render (or reuse) the preview of one material; without OpenGL, warn and skip."""

    order = pyblish.api.ExtractorOrder + 0.1
    families: ClassVar[list[str]] = ["usdbrdf.material"]
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]
    label = "Extract preview (usdbrdf)"

    def process(self, instance):
        from brdf_usd.errors import RenderError
        from brdf_usd.usd import publish

        context = instance.context
        session = context.data["usdbrdfSession"]
        if session.staging is None or not session.with_previews:
            return
        item = session.item(instance.data["primPath"])
        if item.table is None:
            return  # its extraction failed; the integrator reports it
        try:
            publish.preview_item(item, session)
        except RenderError as exc:
            self.log.warning("no preview for %s: %s", item.path, exc)
            return
        instance.data["representations"] = publish.representations(session, item)
