"""``python -m brdf_usd.cli``: the ``usdbrdf`` command."""

from . import run

run()
