"""The method against real measurements: does the edited measurement predict a real sibling?

For a pair A -> B of real materials (the same material measured with another gloss or colour),
both are fitted with the same model (log metric) and A's fit is edited to B's fitted
parameters. Three distances to B's real measurement, in the log metric of :mod:`brdf_usd.fit`
(its weights and 80 degree cut-off) on the bins measured in both: the edited A (under each
transfer), B's own fit (which *is* the edited analytic model, since the edited parameters are
B's fit) and A unedited. The figure per pair is ``d(fit of B) / d(edited A)``: above 1, the
edited measurement is closer to the real sibling than the analytic model with the same
parameters. ``PAIRS`` are the pairs the benchmark was specified with; ``HELD_OUT`` played no
part in choosing the transfer's constants (:mod:`brdf_usd.edit.transfer`).

The ceiling per pair: the best score any uniform scale ``k`` of the default's measured detail
reaches, ``T_k = e (T / e)^k`` with ``k`` in :data:`CEILING_SCALES` chosen *knowing B* (``k = 0``
is the edited analytic model, ``k = 1`` the default). A transfer decides how much of the detail
to keep from A alone, so no such choice beats this figure: it bounds what tuning the residual's
trust can win on each pair.

The blackout figure: the share of measured non-zero coefficients an edit sets to zero (or
below), for GGX roughness x0.5 / x1.5 and ABC B x2 / x0.5, on MERL and RGL materials.

Real data, from the shared data folder (``BRDF_USD_SHARED``, else ``shared`` beside the
checkout, else ``../shared``; see :func:`shared_folder`): MERL materials rebuilt from their neural
fits into a temporary folder, and the RGL tensor-file measurements. Nothing is written elsewhere.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..edit.transfer import TRANSFERS

PAIRS = (
    ("yellow-phenolic", "specular-yellow-phenolic"),
    ("gold-metallic-paint", "gold-metallic-paint3"),
    ("white-fabric", "white-fabric2"),
    ("specular-yellow-phenolic", "specular-violet-phenolic"),
    ("specular-green-phenolic", "specular-maroon-phenolic"),
    ("red-fabric", "red-fabric2"),
    ("blue-acrylic", "white-acrylic"),
)
HELD_OUT = (
    ("silver-metallic-paint", "silver-metallic-paint2"),
    ("green-metallic-paint", "green-metallic-paint2"),
    ("pink-fabric", "pink-fabric2"),
    ("specular-black-phenolic", "specular-white-phenolic"),
    ("green-acrylic", "violet-acrylic"),
    ("red-plastic", "green-plastic"),
    ("color-changing-paint1", "color-changing-paint2"),
    ("blue-metallic-paint", "blue-metallic-paint2"),
    ("specular-red-phenolic", "specular-orange-phenolic"),
    ("two-layer-gold", "two-layer-silver"),
    ("gold-metallic-paint", "gold-metallic-paint2"),
    ("red-phenolic", "specular-red-phenolic"),
    ("yellow-plastic", "red-plastic"),
)
MODELS_COMPARED = ("ggx", "abc")
BLACKOUT_MERL = ("gold-metallic-paint", "nickel", "chrome-steel", "red-plastic",
                 "blue-metallic-paint", "alum-bronze")
BLACKOUT_RGL = ("chm_orange_rgb", "ilm_solo_m_68_rgb", "vch_golden_yellow_rgb")
#: (model, parameter, factor) of the blackout edits.
BLACKOUT_EDITS = (("ggx", "roughness", 0.5), ("ggx", "roughness", 1.5), ("abc", "B", 2.0),
                  ("abc", "B", 0.5))
CUTOFF_DEG = 80.0
#: Materials of the retention, energy and plausibility columns (issue 16): MERL, then RGL.
KEEP_MERL = ("yellow-phenolic", "white-fabric", "gold-metallic-paint3",
             "specular-violet-phenolic", "blue-acrylic", "aluminium", "two-layer-gold",
             "dark-red-paint", "silver-paint", "grease-covered-steel")
KEEP_RGL = ("chm_mint_rgb", "vch_silk_blue_rgb", "cc_nothern_aurora_rgb", "aurora_white_rgb",
            "cm_military_green_rgb")
#: Roughness factors of the retention and energy columns.
ROUGHNESS_FACTORS = (0.5, 0.7, 1.5, 2.0)
#: The five ordinary edits of the plausibility count (GGX).
#: The scales of the measured detail (in log space) that the ceiling tries.
CEILING_SCALES = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
ORDINARY_EDITS = ("roughness x0.5", "roughness x2", "specular x0.5", "specular hue +120",
                  "diffuse x1.3")


def shared_folder() -> Path:
    """``BRDF_USD_SHARED``, else ``shared`` beside the checkout, else ``../shared``."""
    env = os.environ.get("BRDF_USD_SHARED")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[2].parent / "shared"
    return here if here.is_dir() else Path.cwd().parent / "shared"


@dataclass
class Library:
    """Real materials on demand: MERL tables rebuilt into a temporary folder, RGL files read,
    fits cached per (material, model)."""

    shared: Path = field(default_factory=shared_folder)
    folder: Path = field(default_factory=lambda: Path(tempfile.mkdtemp(prefix="usdbrdf-method-")))
    _fits: dict = field(default_factory=dict)

    def available(self) -> str | None:
        """None when the real data is there, else why not."""
        tool = self.shared / "tools" / "nbrdf_to_merl.py"
        weights = self.shared / "data" / "nbrdf" / "merl_nbrdf.npz"
        for p in (tool, weights):
            if not p.is_file():
                return f"real data not available: {p} is absent (set BRDF_USD_SHARED)"
        return None

    def path(self, name: str) -> Path:
        rgl = self.shared / "data" / "rgl" / f"{name}.bsdf"
        if rgl.is_file():
            return rgl
        out = self.folder / f"{name}.binary"
        if not out.is_file():
            tool = self.shared / "tools" / "nbrdf_to_merl.py"
            subprocess.run([sys.executable, str(tool), name, str(out)], check=True,
                           stdout=subprocess.DEVNULL)
        return out

    def load(self, name: str):
        from ..measured import load

        return load(self.path(name))

    def fit(self, name: str, model: str, measured=None):
        key = (name, model)
        if key not in self._fits:
            from ..fit import fit

            self._fits[key] = fit(measured if measured is not None else self.load(name),
                                  model=model, metric="log")
        return self._fits[key]

    def close(self) -> None:
        for p in self.folder.glob("*"):
            p.unlink()
        self.folder.rmdir()


def log_distance(coefficients: np.ndarray, valid: np.ndarray, factors, target) -> float:
    """The log-metric distance of a table on the target's sampling to the target's measurement
    (the fit's metric: weights and cut-off of :func:`brdf_usd.fit.fit_errors`), over the bins
    measured in both."""
    from ..fit.problem import _prepare

    d = _prepare(target, CUTOFF_DEG)
    idx = d.wi.idx
    rho = np.asarray(coefficients)[idx] / np.broadcast_to(np.asarray(factors),
                                                          np.shape(coefficients))[idx]
    both = np.broadcast_to(np.asarray(valid).reshape(len(coefficients), -1),
                           np.shape(coefficients))[idx]
    w = np.where(both, d.w, 0.0)
    w = w / max(float(w.sum()), 1e-300) * float(d.w.sum())
    r = np.log1p(d.ci[:, None] * np.clip(np.nan_to_num(rho), 0.0, None)) - d.log_measured
    return float(np.sqrt(np.sum(w * r * r)))


@dataclass
class PairResult:
    pair: tuple[str, str]
    model: str
    fit_b: float
    unedited: float
    edited: dict  # transfer -> distance
    edited_auto_blend: float
    ceiling: float = math.nan  # the best d(fit of B) / d(T_k) over CEILING_SCALES

    def score(self, transfer: str) -> float:
        """d(fit of B) / d(edited A)."""
        return self.fit_b / self.edited[transfer]

    def to_dict(self) -> dict:
        return {"a": self.pair[0], "b": self.pair[1], "model": self.model,
                "fit_b": self.fit_b, "unedited_a": self.unedited, "edited_a": self.edited,
                "score": {t: self.score(t) for t in self.edited},
                "score_auto_blend_auto": self.fit_b / self.edited_auto_blend,
                "ceiling": self.ceiling}


def scaled_detail(table: np.ndarray, model: np.ndarray, k: float) -> np.ndarray:
    """``model (table / model)^k`` where both are positive, ``table`` elsewhere: the detail an
    edited table carries over its edited model, scaled by ``k`` in log space."""
    both = (table > 0) & (model > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(both, model * np.exp(k * np.log(np.where(both, table / model, 1.0))),
                        table)


def run_pair(lib: Library, a: str, b: str, model: str) -> PairResult:
    """One pair and model (see the module docstring)."""
    from ..edit import EditSession
    from ..models import MODELS

    ma, mb = lib.load(a), lib.load(b)
    fa, fb = lib.fit(a, model, ma), lib.fit(b, model, mb)
    m = MODELS[model]
    wi, wo = mb.directions
    rho_b = m.evaluate(fb.params, wi, wo)
    fit_b = log_distance(rho_b, mb.valid, 1.0, mb)
    unedited = log_distance(ma.coefficients, ma.valid, ma.factors, mb)
    edited = {}
    auto_blend = ceiling = math.nan
    for t in TRANSFERS:
        ed = EditSession(ma, model, fa.params, transfer=t, fit_error=fa.errors.get("log"))
        edited[t] = log_distance(ed.coefficients(fb.params), ma.valid, ma.factors, mb)
        if t == "auto":
            auto_blend = log_distance(ed.coefficients(fb.params, "auto"), ma.valid, ma.factors,
                                      mb)
            table, analytic = ed.coefficients(fb.params), ed.coefficients(fb.params, 1.0)
            ceiling = max(fit_b / log_distance(scaled_detail(table, analytic, k), ma.valid,
                                               ma.factors, mb) for k in CEILING_SCALES)
    return PairResult((a, b), model, fit_b, unedited, edited, auto_blend, ceiling)


def blackout(lib: Library, name: str, model: str, param: str, factor: float) -> dict:
    """Share of the measured non-zero coefficients each transfer sets to <= 0."""
    from ..edit import EditSession

    m = lib.load(name)
    f = lib.fit(name, model, m)
    c = np.asarray(m.coefficients)
    valid = np.broadcast_to(np.asarray(m.valid).reshape(len(c), -1), c.shape)
    live = valid & (c > 0)
    edited = {param: f.params[param] * factor}
    out = {}
    for t in TRANSFERS:
        ed = EditSession(m, model, f.params, transfer=t, fit_error=f.errors.get("log"))
        e = ed.coefficients(edited)
        out[t] = float(np.count_nonzero(live & (e <= 0)) / max(np.count_nonzero(live), 1))
    return out


def _ordinary(edit: str, p: dict) -> dict:
    """The edited GGX parameters of one of :data:`ORDINARY_EDITS` (bounded as the sliders are)."""
    from ..colour import adjust
    from ..models import MODELS

    spec = MODELS["ggx"].parameter
    if edit.startswith("roughness"):
        lo, hi = spec("roughness").bounds
        return {"roughness": float(np.clip(p["roughness"] * float(edit.split("x")[1]), lo, hi))}
    if edit == "specular x0.5":
        return {"specular": tuple(0.5 * np.asarray(p["specular"]))}
    if edit == "specular hue +120":
        return {"specular": tuple(np.clip(adjust(p["specular"], hue=120.0), 0.0, 1.0))}
    return {"diffuse": tuple(np.clip(1.3 * np.asarray(p["diffuse"]), 0.0, 1.0))}


def keeps(lib: Library, name: str, model: str = "ggx") -> dict:
    """Retention and energy of roughness edits and the plausibility of the ordinary edits, per
    transfer (:mod:`brdf_usd.edit.measures`)."""
    from ..edit import EditSession, edit
    from ..edit.measures import energy, retention
    from ..physics import verdict

    m = lib.load(name)
    f = lib.fit(name, model, m)
    source_ok = verdict(m).ok
    wi, wo = m.directions
    out: dict = {"material": name, "source_plausible": source_ok, "transfers": {}}
    for t in TRANSFERS:
        ed = EditSession(m, model, f.params, transfer=t, fit_error=f.errors.get("log"))
        a = ed.arrays
        fit_c = (a.c - a.residual).T
        eps = (a.s * a.eps_rho[:, None]).T
        rows = {}
        for factor in ROUGHNESS_FACTORS:
            p = ed.edited(_ordinary(f"roughness x{factor:g}", f.params))
            e = (a.s * ed.model.evaluate(p, wi, wo).T).T
            tab = ed.coefficients(p)
            ret = retention(a.c.T, fit_c, e, tab, a.valid.T, m.weights, wi, wo, eps, CUTOFF_DEG)
            table = edit(m, f, p, transfer=t)
            rows[f"roughness x{factor:g}"] = {
                "retention": ret, "energy": energy(m, table, model, f.params, p)}
        implausible = []
        for name_e in ORDINARY_EDITS:
            table = edit(m, f, _ordinary(name_e, f.params), transfer=t)
            if not verdict(table, m).ok:
                implausible.append(name_e)
        out["transfers"][t] = {"roughness": rows, "implausible": implausible}
    return out


def keeps_summary(rows: list[dict]) -> dict:
    """Per transfer: the share of roughness cases with retention in [0.7, 1.3] and energy
    within 5%, and the implausible tables from plausible sources."""
    out = {}
    for t in TRANSFERS:
        cases = [c for r in rows for c in r["transfers"][t]["roughness"].values()]
        out[t] = {
            "retention_ok": sum(0.7 <= c["retention"] <= 1.3 for c in cases), "cases": len(cases),
            "energy_ok": sum(abs(c["energy"] - 1.0) <= 0.05 for c in cases),
            "implausible": sum(len(r["transfers"][t]["implausible"]) for r in rows
                               if r["source_plausible"]),
            "edits": len(ORDINARY_EDITS) * sum(r["source_plausible"] for r in rows)}
    return out


def geomean(values) -> float:
    v = np.asarray(list(values), np.float64)
    return float(np.exp(np.mean(np.log(v))))


def pair_summary(rows: list[PairResult]) -> dict:
    """Worst and geomean score per transfer, of ``auto`` with ``blend="auto"`` and of the
    ceiling, over ``rows`` (one model's)."""
    columns = {t: [r.score(t) for r in rows] for t in TRANSFERS}
    columns["auto+blend auto"] = [r.fit_b / r.edited_auto_blend for r in rows]
    columns["ceiling"] = [r.ceiling for r in rows]
    return {k: {"worst": min(v), "geomean": geomean(v)} for k, v in columns.items()}


def run(pairs=PAIRS, held_out=HELD_OUT, models=MODELS_COMPARED, blackout_merl=BLACKOUT_MERL,
        blackout_rgl=BLACKOUT_RGL, progress=None, keep=(*KEEP_MERL, *KEEP_RGL)) -> dict:
    """Every figure of the method benchmark as a JSON-ready dict."""
    lib = Library()
    why = lib.available()
    if why:
        from ..errors import OutputError

        raise OutputError(why)
    try:
        out: dict = {"sets": {}}
        for label, group in (("pairs", pairs), ("held_out", held_out)):
            rows = []
            for a, b in group:
                for model in models:
                    rows.append(run_pair(lib, a, b, model))
                    if progress:
                        progress(f"{label}: {a} -> {b} ({model})")
            summary = {model: pair_summary([r for r in rows if r.model == model])
                       for model in models}
            out["sets"][label] = {"rows": [r.to_dict() for r in rows], "summary": summary}
        black = []
        for name in (*blackout_merl, *blackout_rgl):
            for model, param, factor in BLACKOUT_EDITS:
                black.append({"material": name, "model": model, "edit": f"{param} x{factor:g}",
                              "blackout": blackout(lib, name, model, param, factor)})
                if progress:
                    progress(f"blackout: {name} {model} {param} x{factor:g}")
        out["blackout"] = {"rows": black, "worst": {
            t: max(r["blackout"][t] for r in black) for t in TRANSFERS}}
        rows = []
        for name in keep:
            rows.append(keeps(lib, name))
            if progress:
                progress(f"keeps: {name}")
        out["keeps"] = {"rows": rows, "summary": keeps_summary(rows)}
        return out
    finally:
        lib.close()


def keeps_markdown(keeps_report: dict) -> str:
    """The retention / energy / plausibility table: one row per material, per transfer the
    retention and energy of roughness x0.5 / x0.7 / x1.5 / x2 and the implausible edits."""
    head = " | ".join(f"{t} retention | {t} energy | {t} implausible" for t in TRANSFERS)
    lines = ["**what an edit keeps** (GGX; retention of the measured detail, 0.7-1.3 is kept; "
             "energy = table's brightness change / model's, per roughness x"
             + " / x".join(f"{f:g}" for f in ROUGHNESS_FACTORS)
             + "; implausible tables of the five ordinary edits)", "",
             f"| material | {head} |", "|---|" + "---:|" * (3 * len(TRANSFERS))]
    for r in keeps_report["rows"]:
        cells = []
        for t in TRANSFERS:
            d = r["transfers"][t]
            cells.append(" / ".join(f"{c['retention']:.2f}" for c in d["roughness"].values()))
            cells.append(" / ".join(f"{c['energy']:.2f}" for c in d["roughness"].values()))
            n = len(d["implausible"])
            cells.append(f"{n}" + ("" if r["source_plausible"] else " (source implausible)"))
        lines.append(f"| {r['material']} | " + " | ".join(cells) + " |")
    s = keeps_report["summary"]
    cells = []
    for t in TRANSFERS:
        x = s[t]
        cells += [f"**{x['retention_ok']}/{x['cases']}**", f"**{x['energy_ok']}/{x['cases']}**",
                  f"**{x['implausible']}/{x['edits']}**"]
    lines.append("| in range | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(report: dict) -> str:
    """The README's tables of the method benchmark."""
    lines = []
    for label, data in report["sets"].items():
        lines += [f"**{label}** (d(fit of B) / d(edited A); above 1: the edited measurement is "
                  "closer to B's real measurement than the edited analytic model)", "",
                  "| A -> B | model | " + " | ".join(TRANSFERS)
                  + " | auto, blend auto | ceiling (knowing B) |",
                  "|---|---|" + "---:|" * (len(TRANSFERS) + 2)]
        for r in data["rows"]:
            cells = " | ".join(f"{r['score'][t]:.2f}" for t in TRANSFERS)
            lines.append(f"| {r['a']} -> {r['b']} | {r['model']} | {cells} | "
                         f"{r['score_auto_blend_auto']:.2f} | {r['ceiling']:.2f} |")
        for model, s in data["summary"].items():
            for key in ("worst", "geomean"):
                cells = " | ".join(f"**{s[t][key]:.2f}**"
                                   for t in (*TRANSFERS, "auto+blend auto", "ceiling"))
                lines.append(f"| {key}, {model} | | {cells} |")
        lines.append("")
    if "keeps" in report:
        lines += keeps_markdown(report["keeps"]), ""
    w = report["blackout"]["worst"]
    lines += ["**blackout** (share of measured non-zero coefficients set to zero, worst over "
              f"{len(report['blackout']['rows'])} edits)", "",
              "| " + " | ".join(TRANSFERS) + " |", "|" + "---:|" * len(TRANSFERS),
              "| " + " | ".join(f"{100 * w[t]:.2f}%" for t in TRANSFERS) + " |"]
    return "\n".join(lines)
