"""Regenerate docs/edit_transfers.png: roughness x0.5 of gold-metallic-paint (MERL) and of the
RGL chm_orange paint under the additive transfer and the default (auto), as contact sheets.

    PYTHONPATH=. python docs/make_edit_transfers.py [OUT.png]

Needs the shared real data (``BRDF_USD_SHARED`` or ``../shared``; see
``brdf_usd.benchmarks.method.shared_folder``) and an EGL context.
"""

from __future__ import annotations

import sys
from pathlib import Path

from brdf_usd.benchmarks.method import Library
from brdf_usd.render.sheet import SheetRow, write_contact_sheet

MATERIALS = ("gold-metallic-paint", "chm_orange_rgb")
TRANSFERS = ("additive", "auto")
FACTOR = 0.5
TILE = 200


def main(out: str = "docs/edit_transfers.png") -> None:
    lib = Library()
    try:
        rows = []
        for name in MATERIALS:
            m = lib.load(name)
            f = lib.fit(name, "ggx", m)
            edited = {"roughness": f.params["roughness"] * FACTOR}
            print(f"{name}: roughness {f.params['roughness']:.3f} -> {edited['roughness']:.3f}")
            rows += [SheetRow(name, m, "ggx", f.params, edited, transfer=t,
                              fit_error=f.errors.get("log")) for t in TRANSFERS]
        png, exr = write_contact_sheet(Path(out), rows, size=TILE)
        exr.unlink()  # the page shows the PNG; the 5 MB float master stays out of the repository
        print(png)
    finally:
        lib.close()


if __name__ == "__main__":
    main(*sys.argv[1:])
