"""Pyblish validator of the publish as a whole: the versions folder and the edits layer can be
written."""

from typing import ClassVar

import pyblish.api


class ValidateUsdBrdfOutput(pyblish.api.ContextPlugin):
    """The output folder exists or can be made and is writable; so is the edits layer."""

    order = pyblish.api.ValidatorOrder
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]
    label = "Validate output folder (usdbrdf)"

    def process(self, context):
        from brdf_usd.errors import ValidationError
        from brdf_usd.usd import publish

        session = context.data.get("usdbrdfSession")
        if session is None:
            return
        problems = publish.check_context(session)
        if problems:
            raise ValidationError("; ".join(problems))
