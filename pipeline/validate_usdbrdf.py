"""Pyblish validators: a failing one stops the publish before anything is written."""

from typing import ClassVar

import pyblish.api


class ValidateUsdBrdfMaterial(pyblish.api.InstancePlugin):
    """Files and hashes, fit present and current, edit within bounds, plausible edit."""

    order = pyblish.api.ValidatorOrder
    families: ClassVar[list[str]] = ["usdbrdf.material"]
    label = "Validate measured material (usdbrdf)"

    def process(self, instance):
        from brdf_usd.errors import ValidationError
        from brdf_usd.usd import publish

        problems = publish.validate_item(instance.data["usdbrdfItem"])
        if problems:
            raise ValidationError("; ".join(problems))


class ValidateUsdBrdfOutput(pyblish.api.ContextPlugin):
    """The output folder exists or can be made, and is writable."""

    order = pyblish.api.ValidatorOrder
    label = "Validate output folder (usdbrdf)"

    def process(self, context):
        from brdf_usd.errors import ValidationError
        from brdf_usd.usd import publish

        ctx = context.data.get("usdbrdf")
        if ctx is None:
            return
        problems = publish.check_output(ctx.out)
        if problems:
            raise ValidationError("; ".join(problems))
