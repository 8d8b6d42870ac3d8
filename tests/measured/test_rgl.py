"""RGL tensor files: the warp against closed forms, the reconstruction against hand-derived
values and its own samples, the coefficient view, byte-identical write-back, edits, bad input.

Real data: the 14 isotropic RGB files of ../shared/data/rgl (skipped when absent). Small
synthetic tensor files are written by :func:`tensor_bytes` (the container as the RGL tools write
it: fields in order, each aligned to 8 bytes).
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

import brdf_usd
from brdf_usd.errors import FormatError
from brdf_usd.measured.rgl import (
    LUMINANCE_WEIGHTS,
    RglBrdf,
    Warp2D,
    find_interval,
    parse_fields,
)

CODES = {np.dtype("u1"): 1, np.dtype("<u4"): 5, np.dtype("<f4"): 10, np.dtype("<f8"): 11}


def tensor_bytes(fields: dict, version=(1, 0), magic=b"tensor_file\0") -> bytes:
    """A tensor file holding ``fields`` (name -> array), as the RGL writer lays it out."""
    arrays = {k: np.ascontiguousarray(v) for k, v in fields.items()}
    head = bytearray(magic + struct.pack("<BBI", *version, len(arrays)))
    slots = {}
    for name, a in arrays.items():
        label = name.encode()
        head += struct.pack("<H", len(label)) + label + struct.pack("<HB", a.ndim, CODES[a.dtype])
        slots[name] = len(head)
        head += struct.pack("<Q", 0) + struct.pack(f"<{a.ndim}Q", *a.shape)
    body = bytearray(head)
    for name, a in arrays.items():
        pos = (len(body) + 7) // 8 * 8
        body += b"\0" * (pos - len(body))
        body[slots[name]:slots[name] + 8] = struct.pack("<Q", pos)
        body += a.tobytes()
    return bytes(body)


def synthetic_fields(res=3, n_theta=2, rgb=None) -> dict:
    """A tiny isotropic RGB file: uniform VNDF (the warp is the identity), constant ndf/sigma."""
    theta = np.linspace(0.0, np.pi / 2 * 0.999, n_theta).astype(np.float32)
    if rgb is None:
        x = np.linspace(0.0, 1.0, res)
        rgb = np.empty((1, n_theta, 3, res, res), np.float32)
        for c, (a, b) in enumerate([(0.2, 0.6), (0.1, 0.3), (0.05, 0.0)]):
            rgb[0, :, c] = (a + b * x)[None, None, :]
    lum = np.einsum("ptcyx,c->ptyx", rgb.astype(np.float64), LUMINANCE_WEIGHTS)
    bits = np.ones(n_theta * res * res, np.uint8)
    return {
        "description": np.frombuffer(b"synthetic test material", np.uint8),
        "theta_i": theta,
        "phi_i": np.zeros(1, np.float32),
        "ndf": np.full((2, 4), 2.0, np.float32),
        "sigma": np.full((2, 4), 0.5, np.float32),
        "vndf": np.ones((1, n_theta, 4, 4), np.float32),
        "luminance": lum.astype(np.float32),
        "rgb": rgb,
        "jacobian": np.ones(1, np.uint8),
        "valid": np.packbits(bits),
    }


def unit(theta, phi):
    theta, phi = np.broadcast_arrays(theta, phi)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)


@pytest.fixture(scope="module")
def files(rgl_dir):
    paths = sorted(rgl_dir.glob("*.bsdf"))
    assert len(paths) == 14
    return {p.stem: p for p in paths}


@pytest.fixture(scope="module")
def loaded(files):
    return {name: RglBrdf.read(p) for name, p in files.items()}


# -- the warp, against closed forms -------------------------------------------------------------


def test_find_interval_matches_the_largest_index_below():
    grid = np.array([0.0, 0.1, 0.1, 0.5, 0.9, 1.0])
    x = np.array([-1.0, 0.0, 0.05, 0.1, 0.3, 0.95, 1.0, 2.0])
    got = find_interval(len(grid), len(x), lambda i: grid[i] < x)
    # largest i in [0, n-2] with grid[i] < x (0 where none is)
    want = [max(0, min(len(grid) - 2, int(np.sum(grid < v)) - 1)) for v in x]
    assert got.tolist() == want


def test_linear_density_warp_matches_its_closed_form():
    # density d(x, y) = 1 + x on [0,1]^2 (two nodes in x): CDF_x = (x + x^2/2) / 1.5, y uniform.
    warp = Warp2D(np.array([[[1.0, 2.0], [1.0, 2.0]]]), np.array([0.0]))
    k = np.zeros(5, np.intp)
    w = np.zeros(5)
    u = np.array([[0.0, 0.0], [0.3, 0.2], [0.5, 0.5], [0.9, 0.7], [1.0, 1.0]])
    s, pdf = warp.invert(u, k, w)
    np.testing.assert_allclose(s[:, 0], (u[:, 0] + u[:, 0] ** 2 / 2) / 1.5, atol=1e-14)
    np.testing.assert_allclose(s[:, 1], u[:, 1], atol=1e-14)
    np.testing.assert_allclose(pdf, (1 + u[:, 0]) / 1.5, atol=1e-14)
    back, pdf2 = warp.sample(s, k, w)
    np.testing.assert_allclose(back, u, atol=1e-12)
    np.testing.assert_allclose(pdf2, pdf, atol=1e-12)


def test_warp_round_trip_and_density_on_a_real_vndf(loaded):
    m = loaded["chm_orange_rgb"]
    rng = np.random.default_rng(3)
    s = rng.random((4000, 2))
    theta = rng.uniform(0, np.pi / 2, 4000)  # between the theta_i slices: blended warps
    k, w = m.vndf.weights(theta)
    u, pdf = m.vndf.sample(s, k, w)
    back, pdf_back = m.vndf.invert(u, k, w)
    ok = pdf > 1e-3
    np.testing.assert_allclose(back[ok], s[ok], atol=1e-9)
    np.testing.assert_allclose(pdf_back[ok], pdf[ok], rtol=1e-9)
    # each slice's density integrates to 1 over the unit square (bilinear: trapezoid is exact)
    for t in range(len(m.theta_i)):
        d = m.vndf.data[t].reshape(m.vndf.shape) * np.prod(np.array(m.vndf.shape) - 1)
        integral = np.trapezoid(np.trapezoid(d, dx=1 / 127, axis=1), dx=1 / 127)
        assert integral == pytest.approx(1.0, rel=1e-12)


# -- a synthetic file with a hand-derived reconstruction ------------------------------------------


def test_synthetic_file_evaluates_as_derived_by_hand():
    # Uniform VNDF: the sample square is the half-vector square, u = (sqrt(theta_h / (pi/2)),
    # (phi_h - phi_i + pi) / 2 pi). rgb = a + b u_x per channel, ndf = 2, sigma = 0.5, so
    # BRDF cos(theta_o) = (a + b u_x) * 2 / (4 * 0.5) and rho = (a + b u_x) / cos(theta_o).
    m = RglBrdf(tensor_bytes(synthetic_fields()))
    rng = np.random.default_rng(0)
    wi = unit(rng.uniform(0, 1.3, 500), rng.uniform(-np.pi, np.pi, 500))
    wo = unit(rng.uniform(0, 1.3, 500), rng.uniform(-np.pi, np.pi, 500))
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    ux = np.sqrt(np.arccos(np.clip(h[:, 2], -1, 1)) / (np.pi / 2))
    a = np.array([0.2, 0.1, 0.05])
    b = np.array([0.6, 0.3, 0.0])
    want = (a + b * ux[:, None]) / wo[:, 2:3]
    np.testing.assert_allclose(m.evaluate(wi, wo), want, rtol=1e-6)
    assert m.description == "synthetic test material"
    assert m.format == "rgl" and len(m) == 2 * 9


def test_synthetic_negative_samples_clamp_at_zero_and_horizon_gives_zero():
    f = synthetic_fields()
    f["rgb"] = f["rgb"] - np.float32(1.0)  # all channels negative
    m = RglBrdf(tensor_bytes(f))
    wi = unit(0.3, 0.0)
    assert np.all(m.evaluate(wi, unit(0.4, 2.0)) == 0.0)
    below = np.array([0.0, 0.6, -0.8])
    ok = RglBrdf(tensor_bytes(synthetic_fields()))
    assert np.all(ok.evaluate(wi, below) == 0.0) and np.all(ok.evaluate(below, wi) == 0.0)
    assert np.isnan(ok.evaluate(wi, np.array([np.nan, 0, 1]))).all()
    assert ok.evaluate(np.broadcast_to(wi, (4, 5, 3)), unit(0.4, 2.0)).shape == (4, 5, 3)


# -- real files ---------------------------------------------------------------------------------


def test_reads_all_14_files_and_load_picks_the_format(files, loaded):
    for m in loaded.values():
        t, r, _ = m.shape
        assert (t, r) in {(8, 32), (8, 48)}
        assert len(m) == t * r * r
        assert m.coefficients.shape == m.valid.shape == (len(m), 3)
        assert m.factors.shape == (len(m), 1)
        assert m.description
    assert loaded["irid_flake_paint1_fine_rgb"].resolution == 48
    m = brdf_usd.load(files["chm_orange_rgb"])
    assert isinstance(m, RglBrdf) and m.path == files["chm_orange_rgb"]
    assert RglBrdf.sniff(files["chm_orange_rgb"].read_bytes()[:64])


def test_unedited_write_back_is_byte_identical(files, loaded, tmp_path):
    for name, m in loaded.items():
        src = files[name].read_bytes()
        assert m.to_bytes() == src
        assert m.replace(m.coefficients).to_bytes() == src
    out = loaded["chm_mint_rgb"].save(tmp_path / "mint.bsdf")
    assert out.read_bytes() == files["chm_mint_rgb"].read_bytes()


def test_reconstruction_gives_back_the_samples_at_the_grid_nodes(loaded):
    # At a node the bilinear interpolation is the node itself: evaluate == max(c, 0) / s.
    # Interior nodes only: the x = 0 column holds R samples that all sit at h = n, and the
    # rows y = 0 and y = R-1 are phi_h = -pi and +pi (the same directions; checked below).
    for name, m in loaded.items():
        wi, wo = m.directions
        g = m._grid()
        r = m.resolution
        ok = m.valid[:, 0] & (g["x"] > 0) & (g["y"] > 0) & (g["y"] < r - 1)
        assert ok.mean() > 0.8, name
        got = m.evaluate(wi[ok], wo[ok])
        want = np.maximum(m.coefficients[ok], 0.0) / m.factors[ok]
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-12 * want.max(), err_msg=name)


def test_seam_rows_read_either_side_of_the_seam(loaded):
    for name, m in loaded.items():
        g = m._grid()
        r = m.resolution
        wi, wo = m.directions
        seam = m.valid[:, 0] & (g["x"] > 0) & (g["y"] == r - 1)
        got = m.evaluate(wi[seam], wo[seam]) * m.factors[seam]
        top = np.maximum(m.coefficients[seam], 0)
        bottom = np.maximum(m.coefficients[np.flatnonzero(seam) - (r - 1) * r], 0)  # y = 0
        close = np.minimum(np.abs(got - top), np.abs(got - bottom)).max(axis=1)
        assert np.quantile(close, 0.95) <= 1e-6 * top.max(), name


def test_coefficient_view_is_consistent(loaded):
    # c == s * rho(wi_k, wo_k) for every measured sample but the x = 0 column (all at h = n)
    # and the phi_h = +pi seam row (the reconstruction reads the phi_h = -pi row there), and
    # nodes where the warp's density vanishes (collapsed: no direction maps onto them).
    for name, m in loaded.items():
        wi, wo = m.directions
        g = m._grid()
        r = m.resolution
        ok = m.valid[:, 0] & (g["x"] > 0) & (g["y"] < r - 1) & (g["pdf"] > 0)
        ok &= (m.coefficients >= 0).all(axis=1)
        c = m.coefficients[ok]
        sc = m.factors[ok] * m.evaluate(wi[ok], wo[ok])
        err = np.abs(sc - c) / c.max()
        assert np.quantile(err, 0.99) < 1e-12, name
        assert err.max() < 1e-4, name
        samples = m.samples
        assert np.isnan(samples[~m.valid]).all()
        np.testing.assert_allclose(samples[ok], c / m.factors[ok])


def test_isotropy_positivity_and_reciprocity_level(loaded):
    rng = np.random.default_rng(7)
    n = 20000
    wi = unit(np.arccos(rng.uniform(0.5, 1, n)), rng.uniform(-np.pi, np.pi, n))  # < 60 deg
    wo = unit(np.arccos(rng.uniform(0.5, 1, n)), rng.uniform(-np.pi, np.pi, n))
    a = rng.uniform(0, 2 * np.pi, n)[:, None]

    def rot(v):
        return np.stack([np.cos(a[:, 0]) * v[:, 0] - np.sin(a[:, 0]) * v[:, 1],
                         np.sin(a[:, 0]) * v[:, 0] + np.cos(a[:, 0]) * v[:, 1], v[:, 2]], -1)

    levels = {}
    for name, m in loaded.items():
        rho = m.evaluate(wi, wo)
        assert (rho >= 0).all()
        np.testing.assert_allclose(m.evaluate(rot(wi), rot(wo)), rho, rtol=1e-9,
                                   atol=1e-12 * rho.max())
        la, lb = rho @ LUMINANCE_WEIGHTS, m.evaluate(wo, wi) @ LUMINANCE_WEIGHTS
        levels[name] = np.abs(la - lb).sum() / (0.5 * (la + lb)).sum()
        assert np.corrcoef(np.log(la + 1e-6), np.log(lb + 1e-6))[0, 1] > 0.85, name
    # Reciprocity holds roughly: L1 difference of rho(wi, wo) and rho(wo, wi) relative to rho,
    # directions within 60 deg: 5-62% per file (the reconstruction interpolates linearly between
    # theta_i slices ~0.2 rad apart, which moves sharp peaks), median ~15%.
    assert max(levels.values()) < 0.7
    assert np.median(list(levels.values())) < 0.25


def test_weights_cover_the_visible_hemisphere(loaded):
    for name, m in loaded.items():
        w = m.weights
        assert (w >= 0).all() and (w[~m.valid[:, 0]] == 0).all()
        t = m._grid()["t"]
        th = m.theta_i
        edges = np.concatenate([[0], (th[1:] + th[:-1]) / 2, [np.pi / 2]])
        dwi = 2 * np.pi * (np.cos(edges[:-1]) - np.cos(edges[1:]))
        per_theta = np.bincount(t, weights=w) / dwi
        np.testing.assert_allclose(per_theta, 2 * np.pi, rtol=0.03, err_msg=name)
        assert w.sum() == pytest.approx((2 * np.pi) ** 2, rel=0.015), name


def test_mask_marks_the_measurable_samples(loaded):
    # The packed 'valid' field marks samples whose wo is above the horizon (both polarities
    # occur in the database); measured samples hold the non-zero data.
    for name, m in loaded.items():
        above = m._grid()["wo"][:, 2] > 0
        mask = m.mask.ravel()
        assert np.mean(mask == above) > 0.98, name
        zero = (m.coefficients == 0).all(axis=1)
        assert zero[~mask].mean() > 0.1 and zero[mask].mean() < 0.01, name


def test_luminance_is_recomputed_as_the_pipeline_defines_it(loaded):
    # Stored luminance == Rec.709/sRGB Y of the stored rgb (fitted: 0.212671, 0.715160, 0.072169).
    for name, m in loaded.items():
        lum = m.luminance.reshape(-1).astype(np.float64)
        y = m.coefficients @ LUMINANCE_WEIGHTS
        np.testing.assert_allclose(y, lum, rtol=2e-5, atol=1e-6 * np.abs(lum).max(), err_msg=name)


def test_edited_file_reads_back_the_edit(files, loaded, tmp_path):
    m = loaded["cc_ibiza_sunset_rgb"]
    edited = m.replace(m.coefficients * 0.5)
    path = edited.save(tmp_path / "edit.bsdf")
    again = brdf_usd.load(path)
    v = m.valid
    np.testing.assert_allclose(again.coefficients[v], 0.5 * m.coefficients[v], rtol=1e-7)
    assert np.array_equal(again.coefficients[~v], m.coefficients[~v])
    lum = again.luminance.reshape(-1)
    changed = (again.coefficients != m.coefficients).any(axis=1)
    np.testing.assert_allclose(lum[changed], again.coefficients[changed] @ LUMINANCE_WEIGHTS,
                               rtol=1e-6, atol=1e-9)
    assert np.array_equal(lum[~changed], m.luminance.reshape(-1)[~changed])
    # every other byte (header, field table, other fields, padding) is unchanged
    src, out = files["cc_ibiza_sunset_rgb"].read_bytes(), path.read_bytes()
    assert len(src) == len(out)
    fields = parse_fields(src)
    keep = np.ones(len(src), bool)
    for name in ("rgb", "luminance"):
        f = fields[name]
        keep[f.offset:f.offset + f.nbytes] = False
    assert np.array_equal(np.frombuffer(src, np.uint8)[keep], np.frombuffer(out, np.uint8)[keep])
    # the edit halves rho everywhere (the clamp commutes with a positive scale)
    wi = unit(np.full(50, 0.4), np.zeros(50))
    wo = unit(np.linspace(0.1, 1.2, 50), np.linspace(-3, 3, 50))
    np.testing.assert_allclose(again.evaluate(wi, wo), 0.5 * m.evaluate(wi, wo), rtol=1e-6,
                               atol=1e-9)


def test_replace_keeps_unmeasured_samples_and_checks_input(loaded):
    m = loaded["chm_orange_rgb"]
    c = np.full((len(m), 3), 7.0)
    e = m.replace(c)
    assert np.array_equal(e.coefficients[~m.valid], m.coefficients[~m.valid])
    assert (e.coefficients[m.valid] == 7.0).all()
    with pytest.raises(ValueError, match="shape"):
        m.replace(c[:10])
    c[np.flatnonzero(m.valid[:, 0])[0]] = np.nan
    with pytest.raises(ValueError, match="finite"):
        m.replace(c)


# -- bad input ----------------------------------------------------------------------------------


def write(tmp_path, data: bytes, name="bad.bsdf"):
    p = tmp_path / name
    p.write_bytes(data)
    return p


@pytest.mark.parametrize("cut", [5, 17, 40, 300, -100])
def test_truncated_files_are_refused(tmp_path, cut):
    data = tensor_bytes(synthetic_fields())
    p = write(tmp_path, data[:cut])
    with pytest.raises(FormatError, match=r"bad\.bsdf.*(truncated|bad magic)"):
        RglBrdf.read(p)


def test_bad_magic_version_and_missing_fields(tmp_path):
    f = synthetic_fields()
    with pytest.raises(FormatError, match="bad magic"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f, magic=b"tensor_fila\0")))
    with pytest.raises(FormatError, match=r"unsupported tensor file version 2\.0"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f, version=(2, 0))))
    g = dict(f)
    del g["rgb"], g["ndf"]
    with pytest.raises(FormatError, match="missing fields 'ndf' and 'rgb'"):
        RglBrdf.read(write(tmp_path, tensor_bytes(g)))
    assert not RglBrdf.sniff(b"\x5a\0\0\0\x5a\0\0\0\xb4\0\0\0")


def test_wrong_dtypes_and_shapes_are_refused(tmp_path):
    f = synthetic_fields()
    f["rgb"] = f["rgb"].astype(np.float64)
    with pytest.raises(FormatError, match="'rgb' has dtype float64, expected float32"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f)))
    f = synthetic_fields()
    f["luminance"] = f["luminance"][:, :, :2]
    with pytest.raises(FormatError, match="'luminance' has shape"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f)))
    f = synthetic_fields()
    f["phi_i"] = np.zeros(4, np.float32)
    with pytest.raises(FormatError, match="only isotropic"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f)))
    f = synthetic_fields()
    f["spectra"] = f.pop("rgb")
    with pytest.raises(FormatError, match="spectral file"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f)))


def test_a_field_table_claiming_gigabytes_is_refused_before_allocating(tmp_path):
    data = bytearray(tensor_bytes(synthetic_fields()))
    fields = parse_fields(bytes(data))
    # rewrite rgb's first dimension (1) to 2**40: 2**40 * 2 * 3 * 3 * 3 * 4 bytes claimed
    rgb = fields["rgb"]
    table = bytes(data[: rgb.offset])
    name_at = table.index(b"rgb")
    shape_at = name_at + 3 + 2 + 1 + 8
    data[shape_at:shape_at + 8] = struct.pack("<Q", 2**40)
    with pytest.raises(FormatError, match=r"'rgb' claims \d{13,} bytes .* only \d+ bytes"):
        RglBrdf.read(write(tmp_path, bytes(data)))


def test_non_finite_rgb_is_refused(tmp_path):
    f = synthetic_fields()
    f["rgb"][0, 1, 2, 1, 1] = np.inf
    f["rgb"][0, 0, 0, 0, 0] = np.nan
    with pytest.raises(FormatError, match=r"bad\.bsdf: field 'rgb' holds 2 non-finite"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f)))


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        RglBrdf.read(tmp_path / "none.bsdf")
    with pytest.raises(FormatError, match="folder"):
        RglBrdf.read(tmp_path)


def test_tensor_file_writer_lays_out_files_as_the_rgl_tools(files, loaded):
    from brdf_usd.measured.rgl import field_array, tensor_file

    assert tensor_file(synthetic_fields()) == tensor_bytes(synthetic_fields())
    src = files["chm_orange_rgb"].read_bytes()
    fields = parse_fields(src)
    again = tensor_file({name: field_array(src, f) for name, f in fields.items()})
    assert again == src


def test_numba_kernel_matches_the_numpy_reconstruction(loaded, monkeypatch):
    from brdf_usd.measured.rgl import kernel as rgl

    m = loaded["ilm_solo_m_68_rgb"]
    rng = np.random.default_rng(11)
    n = 30000
    wi = unit(np.arccos(rng.uniform(-0.1, 1, n)), rng.uniform(-np.pi, np.pi, n))
    wo = unit(np.arccos(rng.uniform(-0.1, 1, n)), rng.uniform(-np.pi, np.pi, n))
    wi[:10] = np.nan
    for mode in ("linear", "nearest"):
        monkeypatch.setattr(rgl, "NUMBA_MIN_PAIRS", 1)
        fast, fast_ok = m.evaluate_measured(wi, wo, mode)
        monkeypatch.setattr(rgl, "NUMBA_MIN_PAIRS", 10**12)
        ref, ref_ok = m.evaluate_measured(wi, wo, mode)
        np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-12 * np.nanmax(ref))
        assert np.array_equal(fast_ok, ref_ok)
        assert np.isnan(fast[:10]).all() and (fast[10:] >= 0).all()


def test_replace_shares_the_sampling_geometry(loaded):
    m = loaded["cm_military_green_rgb"]
    e = m.replace(m.coefficients * 2.0)
    fresh = RglBrdf(e.to_bytes())
    for a, b in ((e.weights, fresh.weights), (e.factors, fresh.factors), (e.valid, fresh.valid),
                 (e.directions[1], fresh.directions[1])):
        assert np.array_equal(a, b)
    # samples grazing the horizon (cos theta_o ~ 0) are unmeasured: c / s would be unbounded
    assert np.nanmax(m.samples) < 1e4


def test_a_vndf_slice_without_mass_is_refused(tmp_path):
    f = synthetic_fields()
    f["vndf"][0, 1] = 0.0
    with pytest.raises(FormatError, match=r"'vndf' is all zero for theta_i slice\(s\) \[1\]"):
        RglBrdf.read(write(tmp_path, tensor_bytes(f)))


def test_reconstruction_matches_mitsuba_3(rgl_dir):
    # Reference values from Mitsuba 3.9.1's own 'measured' BSDF (scalar_rgb, float32) at 200
    # random pairs per material; Mitsuba leaves negative rgb unclamped, so compare max(ref, 0).
    import json
    from pathlib import Path

    ref = json.loads((Path(__file__).parent / "data" / "mitsuba_measured.json").read_text())
    for name, v in ref["materials"].items():
        m = RglBrdf.read(rgl_dir / f"{name}.bsdf")
        want = np.maximum(np.array(v["rho"]), 0.0)
        got = m.evaluate(np.array(v["wi"]), np.array(v["wo"]))
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6 * want.max(), err_msg=name)
