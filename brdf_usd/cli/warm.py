"""``usdbrdf warm``: compile every kernel once, so that later processes start warm."""

from __future__ import annotations

import click

from .common import echo_json


@click.command(
    "warm",
    epilog="""\b
Examples:
  usdbrdf warm                     # once after install, or in a container image's build
  NUMBA_CACHE_DIR=/opt/cache usdbrdf warm --json   # a read-only install: the jobs' cache
  NUMBA_CPU_NAME=x86-64-v3 NUMBA_CPU_FEATURES= usdbrdf warm   # for farm nodes of any AVX2 CPU
""",
)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(as_json):
    """Fill numba's kernel cache and the constant arrays beside it by running every kind of
    fit, edit, verdict and RGL read on small synthetic data (nothing is written but the caches).

    A fresh process then loads the compiled kernels instead of compiling them: run it once
    after installing, and in a container image's build step (with the NUMBA_CACHE_DIR the jobs
    will have, if they set one), so render-farm jobs never compile. Takes about a minute with
    an empty cache and about 15 s with a full one (most of it the sample weights of the RGL
    file it writes).

    The kernels are for this machine's CPU model unless NUMBA_CPU_NAME and NUMBA_CPU_FEATURES
    are set (the same in the jobs): NUMBA_CPU_NAME=x86-64-v3 NUMBA_CPU_FEATURES= serves every
    x86-64 CPU with AVX2, where jobs run on other CPU models than the image's build.
    """
    import sys

    from ..warm import warm

    def note(step: str) -> None:
        if sys.stderr.isatty():
            click.echo(f"  warming: {step}", err=True)

    report = warm(progress=note)
    if as_json:
        echo_json(report.to_dict())
        return
    target = (f"for any {report.cpu} CPU" if report.portable else
              f"for this machine's CPU only ({report.cpu}; NUMBA_CPU_NAME and "
              "NUMBA_CPU_FEATURES make them portable)")
    click.echo(f"kernels ready in {report.seconds:.1f} s, {target} (cache: {report.cache_dir}; "
               f"arrays: {report.arrays_dir})")
