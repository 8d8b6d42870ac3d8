"""Pyblish integrator: finish the version (its layer, manifest, read-only folder) and move the
publish's staging folder into it, point the stage at it, and give each instance its
``representations`` (``stagingDir`` where they were extracted, ``publishedPath`` in the
version)."""

from typing import ClassVar

import pyblish.api


class IntegrateUsdBrdfStage(pyblish.api.ContextPlugin):
    """Write the version's layer and manifest, point the stage at it; release the lock."""

    order = pyblish.api.IntegratorOrder
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]
    label = "Integrate version into the stage (usdbrdf)"

    def process(self, context):
        from brdf_usd.errors import ValidationError
        from brdf_usd.usd import publish

        session = context.data.get("usdbrdfSession")
        lock = context.data.pop("usdbrdfLock", None)
        try:
            if session is None or lock is None:
                return
            missing = [i.path for i in session.items if i.table is None or i.mtlx is None]
            if missing:
                raise ValidationError(f"{session.stage_path}: not integrated, extraction "
                                      f"failed for {', '.join(missing)}")
            if session.staging is not None:
                session.previews_made = session.with_previews and all(
                    i.preview is not None for i in session.items)
            publish.integrate(session)
            report = publish.report(session)
            context.data["usdbrdfReport"] = report
            context.data["usdbrdfVersion"] = {
                "version": report.version, "folder": report.version_dir,
                "new": report.new_version, "layer": str(session.version.layer),
                "manifest": str(session.version.manifest_path)}
            for instance in context:
                if instance.data.get("family") == "usdbrdf.material":
                    item = session.item(instance.data["primPath"])
                    instance.data["representations"] = publish.representations(
                        session, item, instance.data.get("stagingDir"))
            if session.unresolved:
                raise ValidationError(f"{session.stage_path}: unresolved dependencies: "
                                      f"{', '.join(session.unresolved)}")
        except BaseException:
            if session is not None:
                publish.discard(session)
            raise
        finally:
            if lock is not None:
                lock.close()
