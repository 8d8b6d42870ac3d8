"""Benchmarks of the GLSL previews: render, parameter change, table upload.

Every figure names its device (``GL_RENDERER``: llvmpipe on CPU-only machines). Baselines are
timed in the same process: the numpy reference renderer of the same picture, and for the
parameter change the naive path that rebuilds the edited table (``EditSession.apply``), uploads it
and renders it. The measured table is the synthetic red plastic (coat, retro-reflection,
noise, holes), trilinear lookup; figures for the analytic model are given beside.
"""

from __future__ import annotations

import os
import statistics
import time
from functools import lru_cache

import numpy as np

from . import Case, Result, median_time

SIZE = 512
FIT = {"diffuse": (0.45, 0.04, 0.03), "specular": (0.04, 0.04, 0.04), "roughness": 0.35}


@lru_cache(maxsize=1)
def _table():
    from ..measured.synthetic import SYNTHETIC_MATERIALS, synthetic_merl

    return synthetic_merl(seed=0, **SYNTHETIC_MATERIALS["red_plastic"])[0]


def _lights(n: int):
    from ..render.scene import LOOKDEV_RIG, Lights

    if n <= len(LOOKDEV_RIG):
        return Lights(LOOKDEV_RIG.directions[:n], LOOKDEV_RIG.radiance[:n])
    rng = np.random.default_rng(0)
    d = rng.normal(size=(n, 3))
    d[:, 2] = np.abs(d[:, 2])  # in front of the sphere, so every light shades pixels
    return Lights(d, np.full((n, 3), 3.0 / n))


def _cpu_ms(fn, repeats: int) -> float:
    """Median process CPU time (all threads, llvmpipe's included) of ``fn()`` in ms.

    On a shared machine the wall time grows with other users' load; CPU time does not, and
    CPU time / cores estimates the wall time of an idle machine.
    """
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return round(statistics.median(times) * 1e3, 3)


def _env_note(r) -> str:
    threads = os.environ.get("LP_NUM_THREADS")
    extra = f", LP_NUM_THREADS={threads}" if threads else ""
    return f"{r.device}, {os.cpu_count()} CPUs{extra}"


def _renders(repeats: int) -> list[Result]:
    from ..render import reference
    from ..render.previews import Renderer, Shading

    table = _table()
    out = []
    with Renderer(SIZE) as r:
        dev = _env_note(r)
        for n, target in ((1, 0.010), (16, 0.060)):
            lights = _lights(n)
            for shade in ("measured", "analytic"):
                s = Shading(shade, "ggx", FIT, None, 0.0, table if shade == "measured" else None)
                r.render(s, lights)  # compile and upload outside the timing

                def frame(s=s, lights=lights):
                    r.draw(s, lights)
                    r.ctx.finish()

                t = median_time(frame, repeats)
                base = median_time(lambda s=s, lights=lights: reference.render(
                    s, SIZE, scene=r.scene, lights=lights), 1 if n > 1 else 3, warmup=0)
                out.append(Result(
                    f"render {SIZE}x{SIZE}, {n} light{'s' if n > 1 else ''}, {shade}", t, target,
                    base, repeats, f"{dev}; baseline numpy reference",
                    {"device": r.device, "cpu_ms": _cpu_ms(frame, repeats)}))
    return out


def _param_change(repeats: int) -> list[Result]:
    from ..edit import EditSession
    from ..render.previews import Renderer, Shading

    table = _table()
    with Renderer(SIZE) as r:
        rough = iter(np.linspace(0.15, 0.6, 10_000))

        def change():
            s = Shading("edited", "ggx", FIT, {**FIT, "roughness": float(next(rough))}, 0.0,
                        table)
            return r.render(s)

        change()
        t = median_time(change, repeats)
        editor = EditSession(table, "ggx", FIT)

        def naive():
            edited = editor.apply({"roughness": float(next(rough))})
            r.render(Shading("measured", measured=edited))

        base = median_time(naive, max(1, repeats // 3), warmup=0)
        return [Result(f"parameter change -> new frame read back ({SIZE}x{SIZE}, 3 lights)",
                       t, 0.050, base, repeats,
                       f"{_env_note(r)}; baseline rebuilds the edited table and uploads it",
                       {"device": r.device, "cpu_ms": _cpu_ms(change, repeats)})]


def _upload(repeats: int) -> list[Result]:
    from ..measured.merl import MerlBrdf
    from ..render.previews import Renderer, table_texels

    table = _table()
    texels = table_texels(table)
    with Renderer(8) as r:

        def upload():
            r.write_table(texels)
            r.ctx.finish()

        t = median_time(upload, repeats)

        def naive():  # a fresh table object: texel preparation + upload
            fresh = MerlBrdf(table.raw.copy())
            t0 = time.perf_counter()
            r.upload(fresh)
            r.ctx.finish()
            return time.perf_counter() - t0

        base = median_time(naive, max(1, repeats // 2))
        mb = texels.nbytes / 1e6
        return [Result(f"table upload (MERL, RGBA32F 3D texture, {mb:.1f} MB)", t, 0.015, base,
                       repeats, f"{_env_note(r)}; baseline includes texel preparation",
                       {"device": r.device, "cpu_ms": _cpu_ms(upload, repeats)})]


CASES = [
    Case("render", _renders),
    Case("render parameter change", _param_change),
    Case("render table upload", _upload),
]
