"""``python -m brdf_usd.fit --table FILE...``: print :func:`brdf_usd.fit.error_table`."""

import sys

from . import error_table

args = sys.argv[1:]
if not args or args[0] != "--table" or len(args) < 2:
    sys.exit("usage: python -m brdf_usd.fit --table FILE [FILE...]")
print(error_table(args[1:]))
