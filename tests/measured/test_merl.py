"""MERL .binary: bin maths against MERL's reader, bit-exact round trip, lookups, bad input."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

import brdf_usd
from brdf_usd.errors import FormatError, UnknownFormatError
from brdf_usd.measured.coordinates import half_diff_from_directions
from brdf_usd.measured.merl import (
    FILE_SIZE,
    N_BINS,
    SCALE,
    MerlBrdf,
    bin_centres,
    bin_indices,
    flat_index,
)


@pytest.fixture(scope="module")
def table():
    rng = np.random.default_rng(1)
    raw = rng.uniform(0.0, 3000.0, size=(3, N_BINS))
    raw[:, rng.random(N_BINS) < 0.01] = -1.0
    return MerlBrdf(raw)


def test_bins_match_merl_reader(vectors):
    cases = json.loads((vectors / "merl_bins.json").read_text())["cases"]
    wi = np.array([c["wi"] for c in cases])
    wo = np.array([c["wo"] for c in cases])
    th, ph, td, pd = half_diff_from_directions(wi, wo)
    np.testing.assert_allclose(th, [c["theta_h"] for c in cases], atol=1e-12)
    np.testing.assert_allclose(ph, [c["phi_h"] for c in cases], atol=1e-12)
    np.testing.assert_allclose(td, [c["theta_d"] for c in cases], atol=1e-12)
    np.testing.assert_allclose(pd, [c["phi_d"] for c in cases], atol=1e-12)
    ih, jd, kp = bin_indices(wi, wo)
    assert np.stack([ih, jd, kp], -1).tolist() == [c["bin"] for c in cases]
    assert flat_index(ih, jd, kp).tolist() == [c["flat_index"] for c in cases]


def test_bin_centres_map_back_to_their_own_bins(table):
    wi, wo = table.directions
    assert np.array_equal(flat_index(*bin_indices(wi, wo)), np.arange(N_BINS))


def test_bin_directions_are_the_general_conversion_of_the_bin_centres_bit_for_bit():
    from brdf_usd.measured.coordinates import directions_from_half_diff
    from brdf_usd.measured.merl import bin_directions

    th, td, pd = bin_centres()
    want = directions_from_half_diff(th, np.zeros_like(th), td, pd)
    got = bin_directions()
    assert all(g.tobytes() == w.tobytes() for g, w in zip(got, want, strict=True))
    np.testing.assert_allclose(np.linalg.norm(got[1], axis=-1), 1.0, rtol=1e-14)


def test_round_trip_is_bit_exact(table, tmp_path):
    path = table.save(tmp_path / "t.binary")
    assert path.stat().st_size == FILE_SIZE
    again = brdf_usd.load(path)
    assert again.format == "merl"
    assert again.to_bytes() == path.read_bytes() == table.to_bytes()
    header = struct.unpack("<3i", path.read_bytes()[:12])
    assert header == (90, 90, 180)


def test_channel_major_layout_and_scales(tmp_path):
    raw = np.zeros((3, N_BINS))
    raw[0, 7], raw[1, 7], raw[2, 7] = 1500.0, 1500.0, 1500.0
    path = MerlBrdf(raw).save(tmp_path / "one.binary")
    doubles = np.frombuffer(path.read_bytes()[12:], "<f8")
    assert doubles[7] == doubles[N_BINS + 7] == doubles[2 * N_BINS + 7] == 1500.0
    m = brdf_usd.load(path)
    # value = raw x (1/1500, 1.15/1500, 1.66/1500), worked by hand
    np.testing.assert_allclose(m.samples[7], [1.0, 1.15, 1.66], rtol=1e-15)
    np.testing.assert_allclose(m.coefficients * SCALE, m.samples, rtol=1e-15)


def test_unmeasured_bins_stay_unmeasured(table):
    replaced = table.replace(np.full((N_BINS, 3), 5.0))
    measured = table.raw >= 0
    assert np.array_equal(replaced.raw[~measured], table.raw[~measured])
    assert np.all(replaced.raw[measured] == 5.0)
    assert np.isnan(table.samples[~table.valid]).all()


def test_lookup_at_bin_centres_returns_the_bin(table):
    wi, wo = table.directions
    idx = np.random.default_rng(2).integers(0, N_BINS, 2000)
    idx = idx[(wi[idx, 2] > 0) & (wo[idx, 2] > 0) & table.valid[idx, 0]]
    expected = table.raw[:, idx].T * SCALE
    got = table.evaluate(wi[idx], wo[idx], interpolation="nearest")
    np.testing.assert_array_equal(got, expected)
    # angles recomputed from the directions sit within ~1e-9 bins of the centre
    got = table.evaluate(wi[idx], wo[idx], interpolation="linear")
    np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_trilinear_halfway_between_two_phi_d_bins():
    th, td, pd = bin_centres()
    raw = np.zeros((3, N_BINS))
    i = flat_index(40, 30, 100)
    raw[:, i] = 1500.0  # rho 1, 1.15, 1.66 in bin (40, 30, 100); its phi_d neighbours are 0
    m = MerlBrdf(raw)
    from brdf_usd.measured.coordinates import directions_from_half_diff

    pd_mid = (pd[i] + pd[i + 1]) / 2  # halfway to bin 101: weight 1/2 by hand
    wi, wo = directions_from_half_diff(th[i], 0.0, td[i], pd_mid)
    np.testing.assert_allclose(m.evaluate(wi, wo), 0.5 * np.array([1.0, 1.15, 1.66]), rtol=1e-9)


def test_evaluate_broadcasts_and_is_zero_below_horizon(table):
    wi = np.broadcast_to([0.0, 0.0, 1.0], (2, 3, 3))
    wo = np.broadcast_to([0.6, 0.0, 0.8], (2, 3, 3))
    assert table.evaluate(wi, wo).shape == (2, 3, 3)
    assert np.all(table.evaluate([0, 0, 1.0], [0.6, 0, -0.8]) == 0)
    assert np.isnan(table.evaluate([np.nan, 0, 1.0], [0.6, 0, 0.8])).all()
    assert np.isnan(table.evaluate([0, 0, 1.0], [np.inf, 0, 0.8])).all()


def test_weights_cover_both_hemispheres(table):
    wi, wo = table.directions
    above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    # the integral of dwi dwo over hemisphere x hemisphere is (2 pi)^2
    assert table.weights[above].sum() == pytest.approx(4 * np.pi**2, rel=2e-3)


def _write(path, header, payload=b""):
    path.write_bytes(struct.pack("<3i", *header) + payload)
    return path


@pytest.mark.parametrize(
    "name, header, payload, words",
    [
        ("short.binary", (90, 90, 180), b"\0" * 800, "truncated"),
        ("dims.binary", (90, 90, 90), b"\0" * 800, "header dimensions"),
        ("huge.binary", (100000, 100000, 100000), b"", r"only \(90, 90, 180\)"),
        ("long.binary", (90, 90, 180), b"\0" * (FILE_SIZE - 12 + 8), "trailing"),
    ],
)
def test_bad_files_are_refused_with_the_file_named(tmp_path, name, header, payload, words):
    path = _write(tmp_path / name, header, payload)
    with pytest.raises(FormatError, match=words) as info:
        brdf_usd.load(path)
    assert str(path) in str(info.value)


def test_header_only_file(tmp_path):
    path = tmp_path / "h.binary"
    path.write_bytes(b"\x5a\0\0")
    with pytest.raises(FormatError, match="truncated"):
        brdf_usd.load(path)


def test_nan_values_are_refused(tmp_path, table):
    raw = table.raw.copy()
    raw[1, 123] = np.nan
    path = tmp_path / "nan.binary"
    path.write_bytes(struct.pack("<3i", 90, 90, 180) + raw.astype("<f8").tobytes())
    with pytest.raises(FormatError, match="non-finite"):
        brdf_usd.load(path)


def test_unknown_content_lists_the_valid_extensions(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello")
    with pytest.raises(UnknownFormatError, match=r"\.binary"):
        brdf_usd.load(path)
    with pytest.raises(FormatError, match="no such file"):
        brdf_usd.load(tmp_path / "missing.binary")


def test_the_lookup_kernel_equals_the_numpy_lookup_bit_for_bit(monkeypatch):
    """Above KERNEL_MIN pairs, a process that has loaded numba runs the lookup's numba kernel;
    one that has not (a one-shot fit or validate) runs numpy: the same values to the last bit,
    unmeasured bins and all, with or without the table of values built."""
    import numba  # noqa: F401 - loaded: the kernel runs

    from brdf_usd.measured import merl

    rng = np.random.default_rng(5)
    raw = rng.uniform(0.0, 2000.0, (3, merl.N_BINS))
    raw[:, rng.random(merl.N_BINS) < 0.3] = -1.0  # holes: unmeasured neighbours drop out
    raw[1, rng.random(merl.N_BINS) < 0.1] = -1.0  # and channels measured apart
    n = merl.VALUES_MIN + 7
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi[:5] = [0.0, 0.0, 1.0]  # normal incidence, retro- and mirror pairs, grazing
    wo[:3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 1e-9], [0.0, 1.0, 0.0]]
    wi[7] = np.nan
    fast = merl.MerlBrdf(raw).evaluate(wi, wo)
    monkeypatch.setattr(merl, "KERNEL_MIN", 10**9)
    slow = merl.MerlBrdf(raw).evaluate(wi, wo)  # from the raw table
    built = merl.MerlBrdf(raw)
    built._values()
    from_values = built.evaluate(wi, wo)  # from the table of values
    for other in (slow, from_values):
        np.testing.assert_array_equal(fast, other)
        assert np.array_equal(np.signbit(fast), np.signbit(other))
