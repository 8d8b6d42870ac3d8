"""The adaptive Mitsuba reference's convergence measure (:func:`brdf_usd.render.mitsuba.noise`)
worked by hand, and the progress bars' switch (:mod:`brdf_usd._progress`)."""

from __future__ import annotations

import numpy as np

from brdf_usd import _progress
from brdf_usd.render.mitsuba import noise


def _sums(passes: list[np.ndarray]):
    stack = np.stack(passes)
    return stack.sum(0), (stack**2).sum(0), len(passes)


def test_noise_is_the_90th_percentile_of_the_relative_standard_error():
    # 10 pixels of level 1 (9 covered, 1 not), passes alternating 1 +- d: the unbiased pass
    # variance is d^2 n / (n - 1), the standard error of the mean d / sqrt(n - 1)
    n, d = 8, np.linspace(0.01, 0.10, 10)
    passes = [np.ones((1, 10, 3)) + (d if k % 2 else -d)[None, :, None] for k in range(n)]
    alpha = np.ones((1, 10))
    alpha[0, -1] = 0.0  # off the sphere: not counted
    se = d[:9] / np.sqrt(n - 1)
    assert np.isclose(noise(*_sums(passes), alpha), np.percentile(se, 90))


def test_dark_pixels_are_judged_against_the_spheres_mean_and_one_pass_is_not_converged():
    n = 4
    levels = np.array([1.0, 1.0, 1.0, 0.01])  # one dark pixel, as noisy in absolute terms
    passes = [levels[None, :, None] + (0.02 if k % 2 else -0.02) for k in range(n)]
    alpha = np.ones((1, 4))
    got = noise(*_sums(passes), alpha)
    mean = levels.mean()
    rel = 0.02 / np.sqrt(n - 1) / np.maximum(levels, mean)
    assert np.isclose(got, np.percentile(rel, 90)) and got < 0.02
    assert noise(*_sums(passes[:1]), alpha) == float("inf")


def test_bars_follow_the_switch(capsys, monkeypatch):
    monkeypatch.setattr(_progress, "DELAY", 0.0)
    try:
        _progress.set_enabled(False)
        with _progress.bar(3, "quiet bar") as b:
            b.update(3)
        assert list(_progress.progress([1, 2], 2, "quiet loop")) == [1, 2]
        assert capsys.readouterr().err == ""
        _progress.set_enabled(True)
        with _progress.bar(3, "loud bar", "pass") as b:
            b.update(3)
        assert "loud bar" in capsys.readouterr().err
    finally:
        _progress.set_enabled(None)
