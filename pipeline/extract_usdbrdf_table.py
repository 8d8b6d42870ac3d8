"""Pyblish extractor of one material's edited table and MaterialX fallback, into the staging
folder of the new version (content-addressed; the source is never touched), listed as the
instance's ``representations`` with that folder as their ``stagingDir``."""

from typing import ClassVar

import pyblish.api


class ExtractUsdBrdfTable(pyblish.api.InstancePlugin):
    """Write the edited table and the MaterialX fallback of one material."""

    order = pyblish.api.ExtractorOrder
    families: ClassVar[list[str]] = ["usdbrdf.material"]
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]
    label = "Extract edited table (usdbrdf)"

    def process(self, instance):
        from brdf_usd.usd import publish

        session = instance.context.data["usdbrdfSession"]
        if session.staging is None:  # unchanged: the current version already has it
            return
        item = session.item(instance.data["primPath"])
        publish.extract_item(item, session)
        for path in item.written:
            self.log.info("wrote %s", path)
        # the publish's own staging folder; the integrator moves it into the version
        instance.data["stagingDir"] = str(session.staging)
        instance.data["representations"] = publish.representations(session, item)
