"""``python -m brdf_usd.usd``: print the schema folder to add to ``PXR_PLUGINPATH_NAME``."""

from .schema import schema_dir

print(schema_dir())
