"""Files that are not what they claim: FIFOs, devices, huge files, names with newlines,
writes over the source, fits made on another file."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import tracemalloc

import pytest

from brdf_usd import load
from brdf_usd.errors import FormatError, SourceOverwriteError
from brdf_usd.measured.synthetic import synthetic_merl

from .conftest import one_error_line


@pytest.fixture(scope="module")
def merl(tmp_path_factory):
    table, _ = synthetic_merl(seed=3, preset="gold")
    return table.save(tmp_path_factory.mktemp("hostile") / "gold.binary")


@pytest.mark.parametrize("name", ["f.binary", "f.bsdf"])
def test_a_fifo_is_refused_without_blocking(cli, tmp_path, name):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    # in a subprocess with a timeout: a regression hangs there, not the test session
    code = "import sys; from brdf_usd.cli import run; sys.argv[0] = 'usdbrdf'; run()"
    for cmd in ("inspect", "fit"):
        proc = subprocess.run([sys.executable, "-c", code, cmd, str(fifo)], capture_output=True,
                              text=True, timeout=60)
        line = one_error_line(proc.returncode, proc.stderr)
        assert "FIFO" in line and str(fifo) in line


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/null"])
@pytest.mark.parametrize("name", ["z.bsdf", "z.binary"])
def test_a_link_to_a_device_is_refused(cli, tmp_path, device, name):
    if not os.path.exists(device):
        pytest.skip(f"{device} is absent")
    link = tmp_path / name
    link.symlink_to(device)
    for cmd in ("inspect", "fit", "validate"):
        line = one_error_line(*cli(cmd, link)[::2])
        assert "character device" in line and str(link) in line
    with pytest.raises(FormatError, match="not a regular file"):
        load(link)


def test_a_folder_is_refused(tmp_path):
    (tmp_path / "d.binary").mkdir()
    with pytest.raises(FormatError, match="folder"):
        load(tmp_path / "d.binary")


@pytest.mark.parametrize("head", [struct.pack("<3i", 90, 90, 91), b"tensor_file\0\x01\x00"
                                  + struct.pack("<I", 1) + struct.pack("<H", 3) + b"rgb"
                                  + struct.pack("<HBQ", 1, 10, 64) + struct.pack("<Q", 1 << 40)])
def test_a_huge_file_with_a_bad_header_is_not_read_whole(tmp_path, head):
    path = tmp_path / ("big.binary" if len(head) == 12 else "big.bsdf")
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(1 << 30)  # sparse: 1 GiB of zeros after the header
    tracemalloc.start()
    try:
        with pytest.raises(FormatError, match=str(path.name)):
            load(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 << 20, f"peak {peak} bytes reading a 1 GiB file with a bad header"


def test_a_newline_in_a_file_name_gives_one_line(cli, tmp_path):
    path = tmp_path / "evil\nusdbrdf: error: forged.binary"
    path.write_bytes(b"\x1b[2J not a brdf")
    for cmd in ("inspect", "fit"):
        line = one_error_line(*cli(cmd, path)[::2])
        assert "evil\\nusdbrdf" in line


def test_save_refuses_the_source_file(merl, tmp_path):
    m = load(merl)
    before = merl.read_bytes()
    with pytest.raises(SourceOverwriteError, match="source"):
        m.save(merl)
    edited = m.replace(m.coefficients * 0.5)
    with pytest.raises(SourceOverwriteError, match=str(merl)):
        edited.save(merl)
    link = tmp_path / "link.binary"
    link.symlink_to(merl)
    with pytest.raises(SourceOverwriteError):
        edited.save(link)
    assert merl.read_bytes() == before
    assert edited.save(tmp_path / "other.binary").is_file()


def test_the_edit_result_refuses_its_source(merl):
    import brdf_usd

    m = load(merl)
    f = brdf_usd.fit(m, model="ggx")
    e = brdf_usd.edit(m, f, {"roughness": 0.2})
    with pytest.raises(SourceOverwriteError):
        e.save(merl)


def test_fit_json_records_the_hash_and_edit_refuses_another_file(cli, merl, tmp_path):
    from brdf_usd.files import sha256_file

    fit_path = tmp_path / "fit.json"
    code, _, err = cli("fit", merl, "-o", fit_path)
    assert code == 0, err
    assert json.loads(fit_path.read_text())["measured_sha256"] == sha256_file(merl)
    other, _ = synthetic_merl(seed=4, preset="red_plastic")
    other = other.save(tmp_path / "plastic.binary")
    out = tmp_path / "out.binary"
    line = one_error_line(*cli("edit", other, "--fit", fit_path, "-o", out)[::2])
    assert str(fit_path) in line and "another file" in line
    assert not out.exists()


def test_openimageio_messages_are_folded_into_the_one_line(cli, tmp_path):
    oiio = pytest.importorskip("OpenImageIO")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"garbage, not an EXR")
    assert oiio.ImageInput.open(str(bad)) is None  # leaves OIIO a pending global error
    line = one_error_line(*cli("inspect", tmp_path / "nope.binary")[::2])
    assert "no such file" in line and "OpenImageIO" in line
    assert oiio.geterror() == ""  # taken: OIIO prints nothing more at exit
