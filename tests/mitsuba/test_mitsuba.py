"""Real Mitsuba 3 on our RGL files: they load, ``bsdf.eval`` agrees with the source, Mitsuba's
own chi-square test accepts their sampling, an edited (re-placed) file evaluates to the edit,
and the path-traced sphere matches the GLSL preview (linear radiance).

Mitsuba's ``eval`` is BRDF * cos(theta_o) in the local frame (z up); it is divided out here.
Relative errors are per channel, over pairs with theta_o < 80 deg where the source is
positive (MERL holds no data at grazing angles).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba", reason="Mitsuba 3 is not installed (pip install "
                                           "brdf_usd[mitsuba])")

from brdf_usd.cli import main  # noqa: E402
from brdf_usd.edit import edit  # noqa: E402
from brdf_usd.edit.replace import replace_edited  # noqa: E402
from brdf_usd.measured.rgl import RglBrdf  # noqa: E402
from brdf_usd.measured.rgl.writer import resample  # noqa: E402
from brdf_usd.measured.synthetic import synthetic_merl  # noqa: E402
from brdf_usd.render import mitsuba as mr  # noqa: E402

GOLD = {"diffuse": (0.05, 0.03, 0.02), "specular": (0.95, 0.64, 0.27), "roughness": 0.4,
        "coat": 0.0, "retro": False, "noise": 0.0, "holes": 0.0}
FIT = {"model": "ggx", "params": {k: GOLD[k] for k in ("diffuse", "specular", "roughness")}}
EDIT = {"roughness": 0.25}
#: Goal of the agreement on MERL sources: p95 of the relative error.
P95 = 0.02
#: The same goal for the edited file (a sharper lobe, roughness 0.4 -> 0.25, on the default
#: 24 x 96^2 grid): measured p95 1.5% on random pairs, 0.7% near-specular.
P95_EDITED = P95
#: Real MERL tables (rebuilt from their neural fits): measured p95 3.3% on random pairs of
#: gold-metallic-paint (1.8% near-specular); the table itself varies by p95 5.5% from bin to
#: bin (nearest against trilinear lookup), detail a 221k-sample file cannot follow.
P95_REAL = 0.045
#: A synthetic clear coat as sharp as blue-acrylic's (GGX roughness 0.04, half width 0.06 deg)
#: over a blue diffuse base: the sharp-lobe case without real data.
COAT = {"diffuse": (0.05, 0.1, 0.4), "specular": (0.04, 0.04, 0.04), "roughness": 0.5,
        "coat": 1.0, "coat_roughness": 0.04, "retro": False, "noise": 0.0, "holes": 0.0}
#: Goal near the mirror (:func:`mirror_bins`): p95 of the relative error.
P95_MIRROR = 0.10
#: Real MERL tables near the mirror, theta_i and theta_o < 60 deg (measured p95: blue-acrylic
#: 8.4%, 19.5% before the lobe window; gold-metallic-paint 2.0%, nickel 3.6%, as before).
#: Out to 80 deg blue-acrylic is at 10.3% (28.7% before): its table disagrees with itself at
#: the pole, where the phi_d bins of theta_h < 0.1 deg are one pair of directions (p95 spread
#: 18%), and an isotropic file exact everywhere else would score 8.5% there.
P95_MIRROR_REAL = {"blue-acrylic": P95_MIRROR, "gold-metallic-paint": 0.04, "nickel": 0.05}


def mirror_bins(source, n: int = 1500, max_deg: float = 80.0, bins: int = 20, seed: int = 5):
    """(wi, wo) at ``n`` random MERL bin centres near the mirror direction: the first ``bins``
    theta_h bins (20: theta_h < 4.4 deg), theta_i and theta_o below ``max_deg``, measured in
    ``source``."""
    from brdf_usd.measured.merl import RES_PD, RES_TD, bin_directions

    wi, wo = bin_directions()
    cos_max = np.cos(np.radians(max_deg))
    near = np.arange(bins * RES_TD * RES_PD)  # theta_h is the slowest index
    near = near[(wi[near, 2] > cos_max) & (wo[near, 2] > cos_max) & source.valid[near, 0]]
    pick = np.random.default_rng(seed).choice(near, min(n, near.size), replace=False)
    return wi[pick], wo[pick]


def _directions(rng, n, max_deg=80.0):
    z = rng.uniform(np.cos(np.radians(max_deg)), 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)


def pairs(seed: int, n: int = 1500):
    """Random pairs and near-specular pairs (mirror direction + 0.05 Gaussian jitter)."""
    rng = np.random.default_rng(seed)
    wi, wo = _directions(rng, n), _directions(rng, n)
    si = _directions(rng, n, 75.0)
    so = si * [-1, -1, 1] + rng.normal(0, 0.05, si.shape)
    so[:, 2] = np.abs(so[:, 2])
    so /= np.linalg.norm(so, axis=1, keepdims=True)
    return {"random": (wi, wo), "near-specular": (si, so)}


def relative_error(got, ref, wo):
    ok = (wo[:, 2] > np.cos(np.radians(80))) & (ref > 0).all(axis=1)
    rel = (np.abs(got - ref) / ref)[ok]
    return float(np.median(rel)), float(np.percentile(rel, 95))


@pytest.fixture(scope="module")
def gold():
    return synthetic_merl(**GOLD)[0]


@pytest.fixture(scope="module")
def gold_file(gold, tmp_path_factory):
    return resample(gold).save(tmp_path_factory.mktemp("rgl") / "gold.bsdf")


@pytest.fixture(scope="module")
def edited_file(gold, tmp_path_factory):
    # the source measurement (MERL) re-placed for the sharper edited lobe, then edited there
    out = replace_edited(gold, FIT, EDIT, transfer="ratio")
    return out.save(tmp_path_factory.mktemp("rgl") / "gold_edited.bsdf")


def test_written_file_loads_in_mitsuba(gold_file):
    bsdf = mr.load_measured(gold_file)
    assert mi.has_flag(bsdf.flags(), mi.BSDFFlags.GlossyReflection)


def test_mitsuba_eval_agrees_with_the_source(gold, gold_file):
    bsdf = mr.load_measured(gold_file)
    ours = RglBrdf.read(gold_file)
    for name, (wi, wo) in pairs(1).items():
        got = mr.eval_rho(bsdf, wi, wo)
        median, p95 = relative_error(got, gold.evaluate(wi, wo), wo)
        print(f"{name}: median {median:.4f} p95 {p95:.4f}")
        assert median < 0.005 and p95 < P95, name
        # Mitsuba and our reader reconstruct the same function (float32 against float64)
        assert relative_error(got, ours.evaluate(wi, wo), wo)[1] < 1e-4


def test_edited_file_evaluates_to_measured_plus_transfer(gold, edited_file):
    bsdf = mr.load_measured(edited_file)
    reference = edit(gold, FIT, EDIT, transfer="ratio")
    for name, (wi, wo) in pairs(2).items():
        median, p95 = relative_error(mr.eval_rho(bsdf, wi, wo), reference.evaluate(wi, wo), wo)
        print(f"{name}: median {median:.4f} p95 {p95:.4f}")
        assert median < 0.005 and p95 < P95_EDITED, name


CHI2_SCRIPT = """
import sys
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
path, x, z = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
sample, pdf = BSDFAdapter("measured", {"type": "measured", "filename": path}, wi=[x, 0.0, z])
test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf, sample_dim=3,
                     sample_count=400_000, res=61, ires=16)
print("CHI2", test.run())
"""


def _llvm_env() -> dict:
    """The environment for Dr.Jit's LLVM backend: the newest system libLLVM >= 16 unless
    DRJIT_LIBLLVM_PATH is set (Dr.Jit cannot compile Mitsuba's kernels with LLVM 14/15)."""
    import glob
    import os
    import re

    env = dict(os.environ)
    if "DRJIT_LIBLLVM_PATH" not in env:
        libs = [(int(m.group(1)), p) for p in glob.glob("/usr/lib/*/libLLVM-*.so")
                if (m := re.search(r"libLLVM-(\d+)\.so$", p))]
        libs = [x for x in libs if x[0] >= 16]
        if libs:
            env["DRJIT_LIBLLVM_PATH"] = max(libs)[1]
    return env


def _chi2(path, theta_deg: float) -> bool:
    """Mitsuba's chi-square test of the measured BSDF's sampling at incidence ``theta_deg``,
    run in its own process (llvm_ad_rgb; numba's LLVM must not share the process).

    ``ires=16`` integrates the pdf over each histogram cell finely enough near the pole, where
    the measured BSDF's pdf has its 1 / (u sin theta_h) Jacobian (Mitsuba's own tests of
    peaked BSDFs use it too): with the default 4, low incidence is rejected on real database
    files as well (chm_orange_rgb at 30 deg), with 16 they pass."""
    t = np.radians(theta_deg)
    proc = subprocess.run([sys.executable, "-c", CHI2_SCRIPT, str(path), str(np.sin(t)),
                           str(np.cos(t))], capture_output=True, text=True, env=_llvm_env(),
                          cwd=path.parent, timeout=600)
    if "CHI2" not in proc.stdout:
        why = (proc.stderr.strip().splitlines() or ["no output"])[0][:200]
        pytest.skip(f"Mitsuba's llvm_ad_rgb variant (needed by its chi2 test) is unusable: "
                    f"{why}")
    print(proc.stdout.strip().splitlines()[0])
    return proc.stdout.strip().endswith("CHI2 True")


@pytest.mark.parametrize("theta_deg", [10.0, 60.0])
def test_chi2_accepts_the_sampling_of_a_written_file(gold_file, theta_deg):
    assert _chi2(gold_file, theta_deg)


def test_chi2_accepts_the_sampling_of_an_edited_file(edited_file):
    assert _chi2(edited_file, 30.0)


@pytest.fixture(scope="module")
def gl_context():
    from brdf_usd.render.context import egl_status, get_context

    ok, why = egl_status()
    if not ok:
        pytest.skip(f"no usable EGL context: {why}")
    return get_context()


#: Mean relative error of the Mitsuba sphere against the GLSL preview (linear radiance, sphere
#: pixels two pixels inside the silhouette, 64x64, 16 spp): measured 2.1% against the GLSL
#: render of the same RGL file (Mitsuba averages each pixel's area where GLSL shades its
#: centre) and 3.6% against the GLSL render of the MERL table (plus the RGL resampling, whose
#: error grows at grazing angles).
RENDER_TOLERANCE = {"rgl": 0.035, "merl": 0.05}
#: The same under the studio map (MIS preview at 512 samples, Mitsuba at 128 spp): measured
#: 2.5% for both at 48 px (the noise of the two renders).
ENV_TOLERANCE = 0.04


def test_mitsuba_sphere_matches_the_glsl_preview(gl_context, gold):
    from scipy.ndimage import binary_dilation, binary_erosion

    from brdf_usd.render.previews import Renderer, Shading

    size = 64
    rgl = resample(gold)
    image = mr.render(rgl, size, spp=16)
    with Renderer(size) as r:
        for name, measured in (("rgl", rgl), ("merl", gold)):
            glsl = r.render(Shading("measured", measured=measured))
            inside = binary_erosion(glsl[..., 3] > 0, iterations=2)
            ref = glsl[..., :3][inside]
            err = np.abs(image[inside] - ref).mean(axis=1) / np.maximum(ref.mean(axis=1), 1e-3)
            print(f"GLSL ({name}) vs Mitsuba: mean relative error {err.mean():.4f}")
            assert err.mean() < RENDER_TOLERANCE[name], name
    assert (image[~binary_dilation(glsl[..., 3] > 0)] == 0).all()  # nothing off the sphere


def test_mitsuba_sphere_under_the_studio_matches_the_glsl_preview(gl_context, gold):
    """The studio map as Mitsuba's envmap (turned by half its width: its u = 0 is our 0.5):
    the path-traced RGL file and the MIS preview of the MERL table and of the RGL file agree."""
    from scipy.ndimage import binary_erosion

    from brdf_usd.render.environment import studio
    from brdf_usd.render.previews import Renderer, Shading
    from brdf_usd.render.scene import Scene

    size = 48
    scene = Scene(environment=studio(512))
    rgl = resample(gold)
    image = mr.render(rgl, size, scene=scene, spp=128)
    with Renderer(size, scene=scene) as r:
        for name, measured in (("rgl", rgl), ("merl", gold)):
            glsl = r.render(Shading("measured", measured=measured))
            inside = binary_erosion(glsl[..., 3] > 0, iterations=2)
            ref = glsl[..., :3][inside]
            err = np.abs(image[inside] - ref).mean(axis=1) / np.maximum(ref.mean(axis=1), 1e-3)
            print(f"studio: GLSL ({name}) vs Mitsuba: mean relative error {err.mean():.4f}")
            assert err.mean() < ENV_TOLERANCE, name


def test_cli_render_writes_an_exr(gold, tmp_path, capsys):
    from brdf_usd.render.images import read_image

    src = gold.save(tmp_path / "gold.binary")
    out = tmp_path / "gold.exr"
    assert main(["render", str(src), "--engine", "mitsuba", "-o", str(out), "--size", "24",
                 "--spp", "4"]) == 0
    pixels, _ = read_image(out)
    assert pixels.shape[:2] == (24, 24) and pixels[12, 12, :3].max() > 0
    assert main(["render", str(src), "-o", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_cli_render_without_mitsuba_names_the_extra(tmp_path):
    code = ("import sys; sys.modules['mitsuba'] = None\n"
            "from brdf_usd.cli import run; run()")
    proc = subprocess.run([sys.executable, "-c", code, "render", str(tmp_path / "a.binary"),
                           "-o", str(tmp_path / "a.exr")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "'mitsuba' extra" in proc.stderr
    assert "brdf_usd[mitsuba]" in proc.stderr
    assert not (tmp_path / "a.exr").exists()


def test_a_sharp_coat_resolves_near_the_mirror(tmp_path):
    """The writer's lobe window (:func:`~brdf_usd.measured.rgl.writer.lobe_window`) resolves a
    clear coat as sharp as blue-acrylic's in Mitsuba: measured p95 8.1% near the mirror, 1.8%
    on random pairs; placed by the NDF alone (``lobe_share=0``) 52% near the mirror."""
    source = synthetic_merl(**COAT)[0]
    wi, wo = mirror_bins(source)
    ref = source.evaluate(wi, wo)
    bsdfs, errors = {}, {}
    for share in (None, 0.0):
        rgl = resample(source, lobe_share=share)
        assert rgl.shape == (24, 96, 96)  # the grid, and so the file size, of a broad lobe
        bsdfs[share] = mr.load_measured(rgl.save(tmp_path / f"coat_{share}.bsdf"))
        errors[share] = relative_error(mr.eval_rho(bsdfs[share], wi, wo), ref, wo)[1]
    print(f"coat near the mirror: p95 {errors[None]:.4f} (by the NDF alone {errors[0.0]:.4f})")
    assert errors[None] < P95_MIRROR < 0.3 < errors[0.0]
    wi, wo = pairs(6, 800)["random"]
    median, p95 = relative_error(mr.eval_rho(bsdfs[None], wi, wo), source.evaluate(wi, wo), wo)
    print(f"coat random pairs: median {median:.4f} p95 {p95:.4f}")
    assert p95 < 0.03


@pytest.mark.realdata
@pytest.mark.parametrize("name", list(P95_MIRROR_REAL))
def test_real_sharp_lobes_convert_within_the_goal_near_the_mirror(merl_from_nbrdf, tmp_path,
                                                                 capsys, name):
    """``usdbrdf convert X.binary X.bsdf`` (the default grid and placement) evaluates in
    Mitsuba within :data:`P95_MIRROR_REAL` of the MERL table near the mirror."""
    from brdf_usd.measured import load

    src = merl_from_nbrdf(name)
    out = tmp_path / f"{name}.bsdf"
    assert main(["convert", str(src), str(out)]) == 0
    capsys.readouterr()
    source = load(src)
    assert RglBrdf.read(out).shape == (24, 96, 96)  # 5.14 MB, inside the reader's budget
    wi, wo = mirror_bins(source, max_deg=60.0)
    median, p95 = relative_error(mr.eval_rho(mr.load_measured(out), wi, wo),
                                 source.evaluate(wi, wo), wo)
    print(f"{name} near the mirror: median {median:.4f} p95 {p95:.4f}")
    assert p95 < P95_MIRROR_REAL[name]
    # Mitsuba samples the lobe-window placement consistently with its pdf (a synthetic coat
    # this sharp is past the chi-square test's own resolution, 61^2 cells, with either placement)
    assert _chi2(out, 30.0)


@pytest.mark.slow
@pytest.mark.realdata
def test_real_merl_in_mitsuba(merl_from_nbrdf, tmp_path):
    from brdf_usd.measured import load

    source = load(merl_from_nbrdf("gold-metallic-paint"))
    path = resample(source).save(tmp_path / "gold-metallic-paint.bsdf")
    bsdf = mr.load_measured(path)
    for name, (wi, wo) in pairs(3).items():
        median, p95 = relative_error(mr.eval_rho(bsdf, wi, wo), source.evaluate(wi, wo), wo)
        print(f"gold-metallic-paint {name}: median {median:.4f} p95 {p95:.4f}")
        assert median < 0.01 and p95 < P95_REAL, name
    assert _chi2(path, 30.0)


def test_cli_render_a_stage_material(gold, tmp_path, capsys):
    from brdf_usd.render.images import read_image
    from brdf_usd.usd.build import build_demo_asset

    src = gold.save(tmp_path / "gold.binary")
    stage = build_demo_asset(tmp_path / "asset", {"gold": src})
    args = ["--size", "16", "--spp", "2"]
    assert main(["render", str(stage), "--material", "/World/Looks/gold", "-o",
                 str(tmp_path / "stage.exr"), *args]) == 0
    assert main(["render", str(src), "-o", str(tmp_path / "file.exr"), *args]) == 0
    # the stage's material is its measured file: the same picture (up to float32 rounding:
    # Mitsuba's threads accumulate in no fixed order)
    np.testing.assert_allclose(read_image(tmp_path / "stage.exr")[0],
                               read_image(tmp_path / "file.exr")[0], rtol=1e-5, atol=1e-7)
    capsys.readouterr()
    assert main(["render", str(stage), "--material", "/World/Looks/nope", "-o",
                 str(tmp_path / "x.exr")]) == 2
    assert main(["render", str(src), "--material", "/World/Looks/gold", "-o",
                 str(tmp_path / "y.exr")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "measured materials" in err and "needs a USD stage" in err
    assert not (tmp_path / "x.exr").exists() and not (tmp_path / "y.exr").exists()


@pytest.mark.slow
@pytest.mark.realdata
def test_real_rgl_round_trip_in_mitsuba(rgl_dir, tmp_path):
    from brdf_usd.measured import load

    from ..conftest import need

    original = need(rgl_dir / "chm_orange_rgb.bsdf")
    path = resample(load(original)).save(tmp_path / "chm_orange_rewritten.bsdf")
    ours, theirs = mr.load_measured(path), mr.load_measured(original)
    for name, (wi, wo) in pairs(4, 800).items():
        median, p95 = relative_error(mr.eval_rho(ours, wi, wo), mr.eval_rho(theirs, wi, wo), wo)
        print(f"chm_orange round trip {name}: median {median:.2e} p95 {p95:.2e}")
        assert p95 < 1e-3, name
    assert _chi2(path, 30.0)


def test_contact_sheet_adds_the_path_traced_reference_columns(gl_context, gold, tmp_path):
    """``--sheet --reference mitsuba``: two more columns, the measured and the edited table
    path-traced under the sheet's lights, which agree with the GLSL columns beside them."""
    from brdf_usd.render.sheet import COLUMNS, SheetRow, contact_sheet, reference_tiles

    row = SheetRow("gold", gold, "ggx", FIT["params"], EDIT, transfer="ratio")
    sheet, meta = contact_sheet([row], size=24, reference="mitsuba")
    assert meta["columns"][-2:] == ["mitsuba: measured", "mitsuba: edited"]
    assert len(meta["columns"]) == len(COLUMNS) + 2
    plain, _ = contact_sheet([row], size=24)
    assert sheet.shape[1] > plain.shape[1]
    from scipy.ndimage import binary_erosion

    from brdf_usd.render.previews import Renderer

    with Renderer(64) as r:
        glsl = [r.render(s) for s in row.shadings()]
    mi_measured, mi_edited = reference_tiles(row, 64, None, spp=16)
    # measured 1.3% and 4.2% (the sharper edited highlight: Mitsuba averages pixel areas, the
    # preview shades pixel centres; 16% at 32 px)
    for ref, got, tol in ((glsl[0], mi_measured, 0.03), (glsl[2], mi_edited, 0.07)):
        inside = binary_erosion(ref[..., 3] > 0, iterations=2)
        rel = np.abs(got[inside] - ref[..., :3][inside]).mean() / ref[..., :3][inside].mean()
        assert rel < tol, rel
    r2 = subprocess.run([sys.executable, "-m", "brdf_usd.cli", "preview",
                         str(tmp_path / "x.binary"), "-o", str(tmp_path / "x.png"),
                         "--reference", "mitsuba"], capture_output=True, text=True)
    assert r2.returncode == 2 and "--sheet" in r2.stderr


def test_the_reference_renders_until_converged_and_sits_on_the_preview_background(gold):
    """Adaptive by default: under the studio it stops once the grain left is under
    :data:`~brdf_usd.render.mitsuba.NOISE` (or at the most samples), under the rig's delta
    lights after the first check; the sheet's tiles have the GLSL tiles' grey off the sphere."""
    from brdf_usd.render.environment import studio
    from brdf_usd.render.scene import Scene
    from brdf_usd.render.sheet import SheetRow, reference_tiles

    rgl = resample(gold)
    info: dict = {}
    image = mr.render(rgl, 16, scene=Scene(environment=studio(64)), info=info, alpha=True)
    assert image.shape == (16, 16, 4)
    assert info["noise"] < mr.NOISE or info["spp"] >= mr.MAX_SPP, info
    assert 2 * mr.PASS_SPP <= info["spp"] <= mr.MAX_SPP
    rig: dict = {}
    mr.render(rgl, 16, info=rig)
    assert rig["spp"] == 2 * mr.PASS_SPP and rig["noise"] < mr.NOISE, rig
    fixed: dict = {}
    mr.render(rgl, 16, spp=300, info=fixed)
    assert fixed == {"spp": 300, "noise": None}  # exactly: passes of 256 + 44
    row = SheetRow("gold", gold, "ggx", FIT["params"], EDIT)
    for tile in reference_tiles(row, 16, None, spp=16):
        corners = tile[[0, 0, -1, -1], [0, -1, 0, -1]]
        np.testing.assert_allclose(corners, np.tile(Scene().background, (4, 1)), rtol=1e-6)
