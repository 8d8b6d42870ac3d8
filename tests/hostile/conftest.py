"""Helpers of the hostile tests: the CLI in-process, one error line, stage surgery."""

from __future__ import annotations

import pytest

from brdf_usd.cli import main


@pytest.fixture
def cli(capsys):
    """Run ``usdbrdf ARGS`` in-process; (exit code, stdout, stderr)."""

    def run(*args):
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return code, out, err

    return run


def one_error_line(code: int, err: str) -> str:
    """The one ``usdbrdf: error:`` line of a refused command (exit 2, no traceback)."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("usdbrdf: error: "), err
    assert "Traceback" not in err
    return lines[0]
