"""Values beyond float range: one line naming the input file and the field, no raw numpy
RuntimeWarning, and ``convert`` blames its input, never its output."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tests.usd.assets import GOLD

from .conftest import one_error_line


@pytest.fixture(scope="module")
def gold(tmp_path_factory):
    from brdf_usd.measured.synthetic import synthetic_merl

    table, _ = synthetic_merl(seed=11, preset="gold")
    return table.save(tmp_path_factory.mktemp("numerics") / "gold.binary")


def _merl_with(gold, out, how: str):
    from brdf_usd.measured.merl import HEADER

    data = gold.read_bytes()
    raw = np.frombuffer(data, "<f8", offset=HEADER.size).copy()
    measured = np.flatnonzero(raw >= 0)
    if how == "all":
        raw[measured] = 1e300
    else:  # spikes in every 1000th measured bin
        raw[measured[::1000]] = 1e200
    out.write_bytes(data[:HEADER.size] + raw.tobytes())
    return out


def _rgl_with_huge_samples(gold, out):
    from brdf_usd.measured import load
    from brdf_usd.measured.rgl.tensor import field_array, tensor_file
    from brdf_usd.measured.rgl.writer import resample

    rgl = resample(load(gold))
    data = rgl.to_bytes()
    fields = {n: field_array(data, f).copy() for n, f in rgl._fields.items()}
    fields["rgb"][:] = 3e38
    out.write_bytes(tensor_file(fields))
    return out


def _run(cli, *args):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = cli(*args)
    raw = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not raw, [str(w.message) for w in raw]
    return code, err, out


@pytest.fixture(scope="module", params=["merl 1e300", "merl spikes 1e200", "rgl 3e38"])
def huge(request, gold):
    out = gold.with_name(request.param.replace(" ", "_") + (".bsdf" if "rgl" in request.param
                                                            else ".binary"))
    if not out.exists():
        if "rgl" in request.param:
            _rgl_with_huge_samples(gold, out)
        else:
            _merl_with(gold, out, "all" if "1e300" in request.param else "spikes")
    return out


@pytest.mark.parametrize("command", ["inspect", "validate", "fit", "convert", "edit"])
def test_a_file_beyond_float_range_is_one_line_naming_file_and_field(cli, huge, command,
                                                                     tmp_path):
    out = tmp_path / ("out.bsdf" if huge.suffix == ".binary" else "out.binary")
    args = {"inspect": [huge], "validate": [huge], "fit": [huge], "convert": [huge, out],
            "edit": [huge, "--set", "roughness=0.1", "-o", out]}[command]
    code, err, _ = _run(cli, command, *args)
    line = one_error_line(code, err)
    assert str(huge) in line and ("channel R" in line or "field 'rgb'" in line), line
    assert str(out) not in line  # the input is to blame, not the output
    assert not out.exists()


def test_a_stored_delta_beyond_float_range_is_one_line(cli, asset):
    from pxr import Sdf

    edits = asset.with_name("shot.edits.usda")
    code, _, err = cli("edit", asset, "--material", GOLD, "--set", "roughness=0.2")
    assert code in (0, 1), err
    layer = Sdf.Layer.FindOrOpen(str(edits))
    layer.GetAttributeAtPath(f"{GOLD}.brdf:edit:roughness").default = 1e308
    assert layer.Save()
    for args in (("edit", asset, "--material", GOLD, "--set", "specular=0.5,0.5,0.5"),
                 ("publish", asset, "--no-previews")):
        code, err, _ = _run(cli, *args)
        line = one_error_line(code, err)
        assert "roughness" in line and "beyond the range of a float" in line
    code, err, out = _run(cli, "validate", asset)
    assert code == 1 and "beyond the range of a float" in out and "Traceback" not in err
