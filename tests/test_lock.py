"""The one lock helper (brdf_usd.files.exclusive_lock, on filelock), between real processes:
natively (flock here), and with the POSIX path disabled (no ``fcntl``: the lock filelock uses
where neither flock nor Windows' LockFileEx exists), which is what this test can check of a
machine without POSIX locks."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from brdf_usd.errors import OutputError, PublishLockedError
from brdf_usd.files import exclusive_lock

ROOT = Path(__file__).resolve().parent.parent

#: A process that takes the lock, says so, and holds it until stdin closes (or it is killed).
HOLD = """
import sys
{prelude}
from brdf_usd.files import exclusive_lock
with exclusive_lock(sys.argv[1], what="test lock"):
    import filelock
    print("held", filelock.FileLock.__name__, flush=True)
    sys.stdin.read()
"""
#: A process that tries the lock for ``wait`` seconds: prints "got" or the busy error.
TRY = """
import sys
{prelude}
from brdf_usd.errors import PublishLockedError
from brdf_usd.files import exclusive_lock
def busy(holder):
    return PublishLockedError("busy" + holder)
try:
    with exclusive_lock(sys.argv[1], float(sys.argv[2]), busy=busy):
        print("got")
except PublishLockedError as exc:
    print(exc)
"""
NO_POSIX = 'sys.modules["fcntl"] = None  # the POSIX path disabled'


def _holder(path: Path, prelude: str = "") -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLD.format(prelude=prelude), str(path)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stdout.readline().split()[0] == "held"
    return p


def _try(path: Path, wait: float, prelude: str = "") -> str:
    r = subprocess.run([sys.executable, "-c", TRY.format(prelude=prelude), str(path),
                        str(wait)], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_one_holder_at_a_time_and_a_killed_holder_releases(tmp_path):
    path = tmp_path / ".x.lock"
    holder = _holder(path)
    try:
        assert _try(path, 0.3) == f"busy (pid {holder.pid})"
        with pytest.raises(PublishLockedError, match=f"pid {holder.pid}"):
            with exclusive_lock(path, 0.2, busy=lambda h: PublishLockedError("busy" + h)):
                pass
    finally:
        holder.kill()  # no release code runs: the system lets the lock go
        holder.wait()
    t0 = time.monotonic()
    assert _try(path, 5.0) == "got"
    assert time.monotonic() - t0 < 5.0
    assert path.read_bytes().strip() == b""  # the pid record is cleared, the file kept


def test_with_the_posix_path_disabled_the_lock_still_excludes(tmp_path):
    path = tmp_path / ".x.lock"
    holder = _holder(path, NO_POSIX)
    try:
        assert _try(path, 0.3, NO_POSIX).startswith("busy")
    finally:
        holder.stdin.close()  # a clean release
        holder.wait(timeout=30)
    assert _try(path, 5.0, NO_POSIX) == "got"


def test_the_posix_path_is_really_disabled():
    code = "import sys\n" + NO_POSIX + (
        "\nimport warnings; warnings.simplefilter('ignore')"
        "\nimport filelock; print(filelock.FileLock.__name__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "SoftFileLock", r.stderr


def test_a_planted_link_is_refused_and_its_target_untouched(tmp_path):
    precious = tmp_path / "precious"
    precious.write_text("keep me")
    lock = tmp_path / ".x.lock"
    lock.symlink_to(precious)
    with pytest.raises(OutputError, match="symbolic link"), exclusive_lock(lock, what="x lock"):
        pass
    lock.unlink()
    lock.hardlink_to(precious)
    with pytest.raises(OutputError, match="hard link"), exclusive_lock(lock, what="x lock"):
        pass
    assert precious.read_text() == "keep me"
