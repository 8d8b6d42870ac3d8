"""Interpolation of two measured materials of a stage into a new Material that publishes like
any other (method 5 on a stage).

The new Material (a sibling of A, authored in the edits layer) is a measured material whose
table is A's (or, for an RGL A sampled unlike B, A resampled on the MERL grid and written
beside the edits layer), fitted, with an edit whose deltas take its fit to
``p_I = p_A + t (p_B - p_A)`` (:func:`brdf_usd.models.space.lerp_params`). It references both
sources and stores the interpolation:

- ``brdf:interpolate:sources`` (relationship): A and B;
- ``brdf:interpolate:t`` (double): the mean ``t`` (per-parameter ``t`` is in the deltas:
  :func:`stored_t` reads it back, :func:`reinterpolate_stage` re-authors it);
- ``brdf:interpolate:weights`` (double[2]): ``w_A, w_B``
  (:func:`brdf_usd.edit.interpolate.interpolation_weights`);
- ``brdf:interpolate:sha256`` (string[2]): the files A's and B's fits were made on.

Publish regenerates ``w_A edit(m_A, p_A, p_I) + w_B edit(m_B, p_B, p_I)`` (B resampled on the
MERL grid when needed); a source that is gone, or whose file or fit changed since, is an error
naming it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..errors import HashMismatchError, ParameterValueError, PrimNotFoundError, StageError

SOURCES = "brdf:interpolate:sources"
T = "brdf:interpolate:t"
WEIGHTS = "brdf:interpolate:weights"
SHA = "brdf:interpolate:sha256"


@dataclass(frozen=True)
class StageSource:
    """A stage material as a source of a blended edit: its file, hash and fit (not its table)."""

    name: str
    file: Path
    sha256: str
    fit_params: dict
    fit_error: float | None
    fit_metric: str

    def load(self):
        from ..measured import load
        from .stage import measured_sha256

        if not self.file.is_file():
            raise StageError(f"interpolation source {self.name}: its file {self.file} is gone")
        if measured_sha256(self.file) != self.sha256:
            raise HashMismatchError(f"interpolation source {self.name}: {self.file} changed "
                                    "since the interpolation; redo `usdbrdf interpolate`")
        return load(self.file)

    def fit(self, model: str):
        from .author import StageFit

        return StageFit(model=model, metric=self.fit_metric, params=dict(self.fit_params),
                        error=self.fit_error, sha256=self.sha256)


@dataclass(frozen=True)
class SourceChoice:
    """The other source of an interpolated material and the weights (module docstring)."""

    source: StageSource
    weights: tuple[float, float]

    @property
    def original_weight(self) -> float:
        return self.weights[0]

    def entries(self, model: str, where: str) -> list[StageSource]:
        return [self.source]

    def source_weights(self) -> tuple[float, ...]:
        return (self.weights[1],)

    def to_dict(self) -> dict:
        s = self.source
        return {"source": s.name, "file": str(s.file), "sha256": s.sha256,
                "fit": s.fit_params, "weights": list(self.weights)}


def read_sources(material, model: str) -> SourceChoice | None:
    """The interpolation stored on a material, checked against B's current fit (None when the
    material is not an interpolation)."""
    from .read import current_fit
    from .stage import get_material

    prim = material.prim
    rel = prim.GetRelationship(SOURCES)
    if not rel:
        return None
    targets = [str(p) for p in rel.GetTargets()]
    weights = [float(w) for w in (prim.GetAttribute(WEIGHTS).Get() or [])]
    shas = list(prim.GetAttribute(SHA).Get() or [])
    if len(targets) != 2 or len(weights) != 2 or len(shas) != 2:
        raise StageError(f"{material.path}: {SOURCES}, {WEIGHTS} and {SHA} must each hold two "
                         "entries (A and B)")
    try:
        b = get_material(prim.GetStage(), targets[1])
    except PrimNotFoundError:
        raise StageError(f"{material.path}: interpolation source {targets[1]} is not a "
                         "measured material of the stage any more") from None
    fb = current_fit(b, model)
    if fb.sha256 != shas[1]:
        raise HashMismatchError(f"{material.path}: interpolation source {b.path} was "
                                f"re-measured (sha256 {fb.sha256[:12]}, interpolated on "
                                f"{shas[1][:12]}); redo `usdbrdf interpolate`")
    source = StageSource(b.path, b.require_file(), fb.sha256, dict(fb.params), fb.error,
                         fb.metric)
    return SourceChoice(source, (weights[0], weights[1]))


@dataclass
class InterpolateRecord:
    material: str
    sources: tuple[str, str]
    model: str
    params: dict
    weights: tuple[float, float]
    resampled: bool

    def to_dict(self) -> dict:
        return {"material": self.material, "sources": list(self.sources), "model": self.model,
                "interpolated": self.params, "weights": list(self.weights),
                "resampled": self.resampled}


def interpolate_stage(stage_path: str | os.PathLike, a: str, b: str,
                      t: float | Mapping[str, float], name: str, model: str = "ggx",
                      blend: float | str = 0.0) -> InterpolateRecord:
    """Add the Material ``name`` beside ``a``: the interpolation of ``a`` and ``b`` at ``t``
    (module docstring), in the edits layer, under the stage's publish lock."""
    from pxr import Tf

    from ..edit import check_blend
    from ..edit.interpolate import interpolation_weights, same_sampling
    from ..measured import load
    from ..measured.convert import to_merl
    from ..models import MODELS
    from ..models.space import check_t
    from . import author as A
    from .build import define_measured_material
    from .lock import stage_lock
    from .read import current_fit
    from .stage import check_stage_file, file_stat, get_material, measured_sha256, open_stage

    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
    with stage_lock(stage_path):
        stage = open_stage(stage_path)
        ma, mb = get_material(stage, a), get_material(stage, b)
        if ma.path == mb.path:
            raise ParameterValueError(f"interpolate {a} with itself: give two materials")
        A.check_models([model], "--model")
        m = MODELS[model]
        check_t(m, t)
        blend_v = check_blend(blend)
        if not name or Tf.MakeValidIdentifier(name) != name:
            raise ParameterValueError(
                f"--name {name!r}: not a valid prim name (letters, digits, _)")
        parent = ma.prim.GetParent()
        new_path = parent.GetPath().AppendChild(name)
        if stage.GetPrimAtPath(new_path):
            raise ParameterValueError(f"{new_path}: already exists; choose another --name")
        fa, fb = current_fit(ma, model), current_fit(mb, model)
        p_i, w1, w2 = interpolation_weights(m, fa.params, fb.params, t)
        A.check_writable(stage)
        layer_path = A.edits_layer_path(stage)
        # a MERL A keeps its table (B is resampled at publish); an RGL A sampled unlike B is
        # resampled on the MERL grid now
        resampled = False
        if ma.format != "merl":
            ta, tb = load(ma.require_file()), load(mb.require_file())
            resampled = not same_sampling(ta, tb)
            del tb
        if resampled:
            from ..files import sha256_bytes

            data = to_merl(ta).to_bytes()
            sha = sha256_bytes(data)
            folder = layer_path.with_name(f"{layer_path.stem}.tables")
            folder.mkdir(exist_ok=True)
            file = folder / f"{name}.{sha[:12]}.binary"
            if not file.is_file():
                from ..files import atomic_write

                with atomic_write(file) as f:
                    f.write(data)
            del ta, data
            from dataclasses import replace

            from ..fit import fit

            own_fit = replace(fit(load(file), model=model, metric=fa.metric), measured_sha256=sha)
            fmt = "merl"
        else:
            file, sha, fmt = ma.require_file(), fa.sha256, ma.format
            own_fit = fa.to_fit()
        with A.editing(stage) as layer:
            prim = define_measured_material(parent, name, A.anchored(layer, file), fmt).GetPrim()
            A.write_measured_sha(prim, measured_sha256(file), file_stat(file))
            A.write_fit(prim, own_fit, sha)
            prim.CreateRelationship(SOURCES).SetTargets([ma.prim.GetPath(), mb.prim.GetPath()])
            _author_interpolation(prim, m, own_fit.params, own_fit.metric, sha, fa, fb, t,
                                  blend_v, None)
        return InterpolateRecord(str(new_path), (ma.path, mb.path), m.name, p_i, (w1, w2),
                                 resampled)


def _author_interpolation(prim, m, base: Mapping, base_metric: str, base_sha: str, fa, fb,
                          t, blend_v, transfer: str | None) -> tuple[dict, float, float]:
    """Author the edit taking the material's own fit ``base`` to ``p_I`` and the ``t``,
    weights and source hashes (module docstring) in the current edit target; (p_I, w_A, w_B).
    """
    from pxr import Sdf, Vt

    from ..edit import edit_request
    from ..edit.interpolate import interpolation_weights
    from ..edit.transfer import DEFAULT_TRANSFER
    from ..models.space import check_t
    from . import author as A

    p_i, w1, w2 = interpolation_weights(m, fa.params, fb.params, t)
    deltas = edit_request(m, base, set=p_i)
    mode, bval = ("auto", 0.0) if blend_v == "auto" else ("fixed", float(blend_v))
    edit = A.StageEdit(model=m.name, deltas=deltas, blend=bval, blend_mode=mode,
                       base_metric=base_metric, base_sha256=base_sha,
                       transfer=transfer or DEFAULT_TRANSFER)
    A.write_edit(prim, edit, base)
    ts = check_t(m, t)
    prim.CreateAttribute(T, Sdf.ValueTypeNames.Double).Set(float(sum(ts.values()) / len(ts)))
    prim.CreateAttribute(WEIGHTS, Sdf.ValueTypeNames.DoubleArray).Set(
        Vt.DoubleArray([float(w1), float(w2)]))
    prim.CreateAttribute(SHA, Sdf.ValueTypeNames.StringArray).Set(
        Vt.StringArray([fa.sha256, fb.sha256]))
    return p_i, w1, w2


def source_paths(material) -> tuple[str, str] | None:
    """(A, B) of an interpolated material (None for another material)."""
    rel = material.prim.GetRelationship(SOURCES)
    if not rel:
        return None
    targets = [str(p) for p in rel.GetTargets()]
    if len(targets) != 2:
        raise StageError(f"{material.path}: {SOURCES} must hold two entries (A and B)")
    return targets[0], targets[1]


def t_of(model, pa: Mapping, pb: Mapping, pi: Mapping, default: float) -> dict[str, float]:
    """The per-parameter ``t`` of interpolated parameters ``pi`` between ``pa`` and ``pb``:
    ``t_k = <x_I - x_A, x_B - x_A> / |x_B - x_A|^2`` in parameter ``k``'s normalised space
    (:func:`brdf_usd.models.space.embed`, where the interpolation is linear), clipped to
    [0, 1]; ``default`` (the stored mean) where ``p_A`` and ``p_B`` agree."""
    import numpy as np

    from ..models import resolve
    from ..models.space import embed

    m = resolve(model)
    xa, xb, xi = (embed(m, p) for p in (pa, pb, pi))
    out, at = {}, 0
    for spec in m.parameters:
        n = 3 if spec.kind == "colour" else 1
        d = xb[at:at + n] - xa[at:at + n]
        dd = float(np.dot(d, d))
        out[spec.name] = (float(min(1.0, max(0.0, np.dot(xi[at:at + n] - xa[at:at + n], d)
                                              / dd))) if dd > 1e-18 else float(default))
        at += n
    return out


def stored_t(material, model: str) -> dict[str, float] | None:
    """The per-parameter ``t`` of an interpolated material's stored edit (:func:`t_of` between
    A's and B's current fits; None for a material that is not an interpolation)."""
    from .read import current_fit, resolve_edit
    from .stage import get_material

    paths = source_paths(material)
    if paths is None:
        return None
    stage = material.prim.GetStage()
    fa, fb = (current_fit(get_material(stage, p), model) for p in paths)
    _, edit, params = resolve_edit(material, material.sha256())
    mean = material.prim.GetAttribute(T).Get() if material.prim.GetAttribute(T) else None
    mean = 0.5 if mean is None else float(mean)
    if edit is None or edit.model != model:
        return {n: mean for n in fa.params}
    return t_of(model, fa.params, fb.params, params, mean)


def reinterpolate_stage(stage_path: str | os.PathLike, material: str,
                        t: float | Mapping[str, float], model: str | None = None,
                        blend: float | str | None = None, transfer: str | None = None
                        ) -> InterpolateRecord:
    """Re-author an interpolated material at another ``t`` (a number or a mapping parameter
    -> t) from its sources' current fits, as :func:`interpolate_stage` authored it; ``blend``
    and ``transfer``: None keeps the stored ones. Under the stage's publish lock."""
    from ..edit import check_blend
    from ..edit.transfer import check_transfer
    from ..models import MODELS
    from ..models.space import check_t
    from . import author as A
    from .large_edit import write_choice
    from .lock import stage_lock
    from .read import current_fit
    from .stage import check_stage_file, get_material, open_stage

    check_stage_file(stage_path)  # a missing stage is a StageError before any lock file is made
    with stage_lock(stage_path):
        stage = open_stage(stage_path)
        mat = get_material(stage, material)
        paths = source_paths(mat)
        if paths is None:
            raise StageError(f"{mat.path}: not an interpolated material (no {SOURCES}); make "
                             "one with `usdbrdf interpolate`")
        old = A.read_edit(mat.prim)
        model = model or (old.model if old is not None else "ggx")
        A.check_models([model], mat.path)
        m = MODELS[model]
        check_t(m, t)
        blend_v = check_blend(blend) if blend is not None else (
            old.blend_value if old is not None else 0.0)
        transfer = check_transfer(transfer) if transfer is not None else (
            old.transfer if old is not None else None)
        ma, mb = (get_material(stage, p) for p in paths)
        fa, fb = current_fit(ma, model), current_fit(mb, model)
        base = current_fit(mat, model)
        A.check_writable(stage)
        with A.editing(stage) as layer:
            p_i, w1, w2 = _author_interpolation(mat.prim, m, base.params, base.metric,
                                                base.sha256, fa, fb, t, blend_v, transfer)
            write_choice(mat.prim, None, layer)
        return InterpolateRecord(mat.path, (ma.path, mb.path), m.name, p_i, (w1, w2),
                                 base.sha256 != fa.sha256)
