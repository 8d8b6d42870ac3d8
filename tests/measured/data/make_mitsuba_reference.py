"""Regenerate mitsuba_measured.json: Mitsuba 3's own 'measured' BSDF at random direction pairs.

Run in a separate environment (``pip install mitsuba==3.9.1 numpy``; not a project dependency)
from the project root: ``python tests/measured/data/make_mitsuba_reference.py``.
"""

import json
from pathlib import Path

import mitsuba as mi
import numpy as np

MATERIALS = ["chm_orange_rgb", "aurora_white_rgb", "irid_flake_paint1_fine_rgb", "chm_mint_rgb",
             "vch_golden_yellow_rgb"]
RGL = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "rgl"


def main() -> None:
    mi.set_variant("scalar_rgb")
    rng = np.random.default_rng(0)
    n = 200

    def dirs():
        ct = rng.uniform(np.cos(np.radians(80)), 1, n)
        ph = rng.uniform(-np.pi, np.pi, n)
        st = np.sqrt(1 - ct**2)
        return np.stack([st * np.cos(ph), st * np.sin(ph), ct], -1)

    out = {"about": "rho(wi, wo) = Mitsuba 3.9.1 'measured' BSDF eval (scalar_rgb) / cos(theta_o) "
           "at random direction pairs (seed 0, both within 80 deg), for RGL files of "
           "../shared/data/rgl; wi is si.wi (the incident elevation parameter of the file), wo the "
           "evaluated direction. Mitsuba does not clamp negative rgb (pbrt-v4 and powitacq_rgb "
           "do, as brdf_usd does).", "materials": {}}
    for name in MATERIALS:
        bsdf = mi.load_dict({"type": "measured", "filename": str(RGL / f"{name}.bsdf")})
        wi, wo = dirs(), dirs()
        rho = []
        for a, b in zip(wi, wo, strict=True):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*a)
            v = bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*b))
            rho.append([float("%.9g" % (float(v[c]) / b[2])) for c in range(3)])
        out["materials"][name] = {"wi": np.round(wi, 12).tolist(), "wo": np.round(wo, 12).tolist(),
                                  "rho": rho}
    path = Path(__file__).with_name("mitsuba_measured.json")
    path.write_text(json.dumps(out, separators=(",", ":")))


if __name__ == "__main__":
    main()
