"""Pyblish validator of one measured material: a failure stops the publish before anything
is written."""

from typing import ClassVar

import pyblish.api


class ValidateUsdBrdfMaterial(pyblish.api.InstancePlugin):
    """Files and hashes, fit present and current, edit within bounds, plausible edit."""

    order = pyblish.api.ValidatorOrder
    families: ClassVar[list[str]] = ["usdbrdf.material"]
    hosts: ClassVar[list[str]] = ["python", "shell", "usdbrdf"]
    label = "Validate measured material (usdbrdf)"

    def process(self, instance):
        from brdf_usd.errors import ValidationError
        from brdf_usd.usd import publish

        session = instance.context.data["usdbrdfSession"]
        problems = publish.validate_item(session.item(instance.data["primPath"]))
        if problems:
            raise ValidationError("; ".join(problems))
