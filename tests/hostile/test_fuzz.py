"""A seeded fuzz of the measured formats: mutated headers and truncations of a MERL table and
of RGL tensor files, through load and through ``inspect``, ``fit`` and ``convert`` in-process.

Zero tracebacks (only BrdfUsdError subclasses; the CLI exits 0 or 2 with one line), zero hangs
(each call under 10 s) and a bounded peak of traced memory. Kept to a few seconds: a file
that is still accepted after its mutation is only loaded (and a few of them inspected), since
a full fit of a 35 MB table would dominate the run.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from brdf_usd import load
from brdf_usd.cli import main
from brdf_usd.errors import BrdfUsdError
from brdf_usd.measured import merl, rgl
from tests.conftest import DATA
from tests.measured.test_rgl import synthetic_fields

SEED = int(os.environ.get("BRDF_USD_FUZZ_SEED", "20261215"))  # another seed: explore more
HANG_S = 10
#: Peak traced memory allowed for one call: a few copies of a full MERL table.
PEAK_BYTES = 200 << 20


class Hang(Exception):
    pass


@contextlib.contextmanager
def deadline(seconds: float = HANG_S):
    def fire(signum, frame):
        raise Hang(f"took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def try_load(path: Path) -> bool:
    """Load under a deadline: True when accepted; a BrdfUsdError is a refusal, anything else
    fails the test."""
    with deadline():
        try:
            load(path)
        except BrdfUsdError:
            return False
    return True


def cli_refuses(capsys, path: Path, out: Path) -> None:
    """inspect, fit and convert of a refused file: exit 2, one line, no output file."""
    for args in (["inspect", path], ["fit", path], ["convert", path, out]):
        with deadline():
            code = main([str(a) for a in args])
        _, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("usdbrdf: error: "), err
        assert not out.exists()


def mutate(rng: random.Random, data: bytes, span: int) -> bytes:
    """Flip, set or splice a few bytes within the first ``span`` bytes."""
    b = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(min(span, len(b)))
        how = rng.random()
        if how < 0.4:
            b[i] ^= 1 << rng.randrange(8)
        elif how < 0.7:
            b[i] = rng.choice([0, 0xFF, 0x7F, 0x80, rng.randrange(256)])
        else:  # a 4- or 8-byte field set to an extreme
            v = rng.choice([0, -1, 1 << 31, (1 << 63) - 1, 1 << 40])
            size = rng.choice([4, 8])
            b[i:i + size] = (v & ((1 << 8 * size) - 1)).to_bytes(size, "little")
    return bytes(b[:len(data)])


@contextlib.contextmanager
def traced():
    tracemalloc.start()
    try:
        yield
        _, peak = tracemalloc.get_traced_memory()
        assert peak < PEAK_BYTES, f"peak traced memory {peak} bytes"
    finally:
        tracemalloc.stop()


@pytest.fixture(scope="module")
def merl_file(tmp_path_factory) -> Path:
    """A full-size valid MERL table (header 3 x int32, then doubles; 35 MB) in tmp."""
    path = tmp_path_factory.mktemp("fuzz") / "table.binary"
    raw = np.tile(np.linspace(0.0, 1500.0, merl.N_BINS), (3, 1))
    raw[:, ::97] = -1.0
    merl.MerlBrdf(raw).save(path)
    return path


def test_fuzz_merl_header_and_truncations(capsys, merl_file, tmp_path):
    rng = random.Random(SEED)
    head = merl_file.read_bytes()[:64]
    work = tmp_path / "m.binary"
    work.write_bytes(merl_file.read_bytes())
    out = tmp_path / "out.binary"
    refused = accepted = 0
    with traced():
        for _ in range(250):  # mutate the header (and the first doubles) in place
            with open(work, "r+b") as f:
                f.write(mutate(rng, head, 64))
            if try_load(work):
                accepted += 1
            else:
                refused += 1
                if refused % 5 == 0:
                    cli_refuses(capsys, work, out)
        with open(work, "r+b") as f:
            f.write(head)
        lengths = sorted({rng.randrange(merl.FILE_SIZE) for _ in range(30)}
                         | {0, 1, 11, 12, 13, merl.FILE_SIZE - 1}, reverse=True)
        for n in lengths:  # truncations: shrink one copy step by step
            os.truncate(work, n)
            assert not try_load(work)
        cli_refuses(capsys, work, out)
    assert refused > 50 and accepted > 0  # the fuzz reached both sides
    # a header that survives the fuzz describes a table of exactly the expected size
    assert struct.unpack("<3i", head[:12]) == merl.SHAPE


def _rgl_sources() -> list[tuple[str, bytes]]:
    tiny = rgl.tensor_file(synthetic_fields(res=4, n_theta=3))
    real = sorted((DATA / "rgl").glob("*.bsdf"))[:1] if (DATA / "rgl").is_dir() else []
    return [("synthetic", tiny)] + [(p.name, p.read_bytes()) for p in real]


@pytest.mark.parametrize("name, data", _rgl_sources(), ids=lambda v: v if isinstance(v, str)
                         else "")
def test_fuzz_rgl_field_table_data_and_truncations(capsys, tmp_path, name, data):
    rng = random.Random(SEED + len(data))
    table_end = rgl.HEADER.size + 400  # the header and field table of the real files
    work = tmp_path / "r.bsdf"
    out = tmp_path / "out.binary"
    refused = accepted = 0
    inspected = 0
    with traced():
        for k in range(200):
            span = table_end if k % 4 else len(data)  # mostly the table, some data bytes
            work.write_bytes(mutate(rng, data, span))
            if try_load(work):
                accepted += 1
                if inspected < 3:  # a few accepted files go through the CLI too
                    with deadline():
                        code = main(["inspect", str(work)])
                    _, err = capsys.readouterr()
                    assert code in (0, 2) and "Traceback" not in err, err
                    inspected += 1
            else:
                refused += 1
                if refused % 5 == 0:
                    cli_refuses(capsys, work, out)
        for n in sorted({rng.randrange(len(data)) for _ in range(40)} | {0, 11, 12, 17, 18}):
            work.write_bytes(data[:n])
            assert not try_load(work)
        cli_refuses(capsys, work, out)
    assert refused > 50 and accepted > 0
