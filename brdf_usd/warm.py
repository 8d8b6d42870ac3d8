"""Fill numba's kernel cache once, so that later processes never compile (``usdbrdf warm``).

The kernels are compiled on first use and cached on disk (numba's ``cache=True``: beside the
package in ``__pycache__`` where that is writable, else in ``NUMBA_CACHE_DIR`` or the user's
cache folder). A fresh container or render-farm job would pay that compile on its first command;
a container image runs ``usdbrdf warm`` once at build time instead (with the same
``NUMBA_CACHE_DIR``, if it sets one, as the jobs will have).

:func:`warm` compiles what the commands use by running them on small synthetic data of every
kind they meet: a full measured-like MERL table (the parallel passes run on full tables only),
every model's fit, lobe and colour edits under every transfer, the plausibility verdict, an RGL
file written from the MERL table and read, evaluated and lobe-edited (every model and transfer:
the lobe kernels are specialised on the model, the transfer and the factors' layout), and the
preview's texel preparation. It writes nothing but numba's cache and the array cache beside it
(:mod:`brdf_usd._array_cache`: the MERL bins' directions, weights and geometry, the albedo
quadratures; its own data lives in a temporary folder).

numba keys every cache entry on the CPU it compiled for, this machine's model and features by
default: an image warmed on one CPU model and run on another compiles again in every job. The
report says which (:func:`kernel_target`); ``NUMBA_CPU_NAME`` with ``NUMBA_CPU_FEATURES`` set
in the image's environment (``x86-64-v3`` and empty: any x86-64 with AVX2) makes the entries
serve every such machine (docs/install.md gives what that costs the warm kernels).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class WarmReport:
    """What :func:`warm` did: the steps with their seconds, and where the caches are."""

    steps: dict[str, float] = field(default_factory=dict)
    cache_dir: str = ""
    #: Where the constant arrays went (:mod:`brdf_usd._array_cache`).
    arrays_dir: str = ""
    #: The CPU the kernels were compiled for (:func:`kernel_target`).
    cpu: str = ""
    #: Whether they serve any CPU of that name, not only this machine's model and features.
    portable: bool = False

    @property
    def seconds(self) -> float:
        return sum(self.steps.values())

    def to_dict(self) -> dict:
        return {"seconds": round(self.seconds, 2), "cache_dir": self.cache_dir,
                "arrays_dir": self.arrays_dir, "cpu": self.cpu, "portable": self.portable,
                "steps": {k: round(v, 2) for k, v in self.steps.items()}}


def cache_dir() -> str:
    """Where numba caches the package's kernels: ``NUMBA_CACHE_DIR`` if set, else the
    package's ``__pycache__`` folders (or the user's cache folder where those are read-only)."""
    explicit = os.environ.get("NUMBA_CACHE_DIR")
    if explicit:
        return explicit
    return str(Path(__file__).resolve().parent / "**" / "__pycache__")


def kernel_target() -> tuple[str, bool]:
    """The CPU numba compiles for (``NUMBA_CPU_NAME``, else this machine's model), and whether
    its cache entries serve other machines: numba keys each entry on the CPU name and feature
    list, which are this machine's own unless ``NUMBA_CPU_FEATURES`` is set (empty with
    ``NUMBA_CPU_NAME=generic``). Loads numba."""
    from numba.core import config
    from numba.core.registry import cpu_target

    name = cpu_target.target_context.codegen().magic_tuple()[1]
    return str(name), config.CPU_NAME is not None and config.CPU_FEATURES is not None


def _steps(folder: Path) -> list[tuple[str, Callable[[], object]]]:
    import numpy as np

    import brdf_usd
    from brdf_usd.measured.synthetic import synthetic_merl
    from brdf_usd.physics import verdict

    from .edit.transfer import TRANSFERS

    table = synthetic_merl(seed=0, preset="gold")[0]
    fits: dict = {}
    lobe = {"ggx": "roughness", "ashikhmin_shirley": "exponent", "abc": "B"}
    colour = {"ggx": "specular", "ashikhmin_shirley": "specular", "abc": "A"}

    def fit(model):
        def run():
            fits[model] = brdf_usd.fit(table, model, "log")
        return run

    def edits(model):
        def run():
            f = fits[model]
            base = f.params[lobe[model]]
            for transfer in TRANSFERS:
                e = brdf_usd.edit(table, f, {lobe[model]: base * 0.8}, transfer=transfer,
                                  blend="auto")  # auto: the clamped-fraction passes too
                brdf_usd.edit(table, f, {colour[model]: (0.5, 0.3, 0.2)}, transfer=transfer,
                              blend="auto")
            verdict(e, table)
        return run

    def rgl():
        from brdf_usd.measured.rgl.writer import resample

        path = resample(table).save(folder / "warm.bsdf")
        measured = brdf_usd.load(path)
        n = np.array([[0.0, 0.0, 1.0]])
        measured.evaluate(n, n)
        f = brdf_usd.fit(measured, "ggx", "log")
        edited = brdf_usd.edit(measured, f, {"roughness": f.params["roughness"] * 0.8})
        verdict(edited, measured)
        # its factors are one per sample: the lobe kernels of that layout, for every model and
        # transfer (a MERL table's are one per channel), on its own samples (quicker than the
        # re-placement above, which runs the same kernels)
        for model in lobe:
            f = brdf_usd.fit(measured, model, "log")
            for transfer in TRANSFERS:
                brdf_usd.edit(measured, f, {lobe[model]: f.params[lobe[model]] * 0.8},
                              transfer=transfer, blend="auto", placement="keep")

    def texels():
        try:
            from brdf_usd.render.tables import table_texels
        except ImportError:  # no 'preview' extra: nothing of it to compile
            return
        table_texels(table)

    steps = [(f"fit {m}", fit(m)) for m in lobe]
    steps += [(f"edit {m}", edits(m)) for m in lobe]
    return [*steps, ("rgl", rgl), ("preview texels", texels)]


def warm(progress: Callable[[str], None] | None = None) -> WarmReport:
    """Compile (or load from the cache) every kernel the commands use; see the module
    docstring. ``progress`` is called with each step's name before it runs."""
    from ._array_cache import flush, root

    report = WarmReport(cache_dir=cache_dir(), arrays_dir=str(root()))
    with tempfile.TemporaryDirectory(prefix="usdbrdf-warm-") as tmp:
        t0 = time.perf_counter()
        steps = _steps(Path(tmp))
        report.steps["data"] = time.perf_counter() - t0
        for name, step in steps:
            if progress is not None:
                progress(name)
            t0 = time.perf_counter()
            step()
            report.steps[name] = time.perf_counter() - t0
        t0 = time.perf_counter()
        flush()  # the constant arrays on disk before the report says where they are
        report.steps["arrays"] = time.perf_counter() - t0
    report.cpu, report.portable = kernel_target()
    return report
