"""``usdbrdf env``: the variables a process that does not import brdf_usd needs to see the
usdBrdf schemas and shader definitions (a DCC, a render farm job, ``usdview``)."""

from __future__ import annotations

import click

from .common import echo_json


def _sh(name: str, value: str) -> str:
    return f"export {name}='{value.replace(chr(39), chr(39) + chr(92) + chr(39) * 2)}';"


def _csh(name: str, value: str) -> str:
    return f"setenv {name} '{value.replace(chr(39), chr(39) + chr(92) + chr(39) * 2)}';"


@click.command(
    "env",
    epilog="""\b
Examples:
  eval "$(usdbrdf env)"            # sh, bash, zsh
  eval `usdbrdf env --csh`         # csh, tcsh
  usdbrdf env --json               # for rez packages and launchers
""",
)
@click.option("--csh", "form", flag_value="csh", help="Print setenv lines for csh and tcsh.")
@click.option("--sh", "form", flag_value="sh", default=True, help="Print export lines (default).")
@click.option("--json", "form", flag_value="json",
              help="Print JSON: the final values, and our paths to prepend per variable.")
def command(form):
    """Print the environment that lets other processes see the usdBrdf schemas and shaders.

    Values are the current ones with our folders prepended, so running it twice changes
    nothing. A broken installation (schema or shader files missing) is named in one line on
    stderr, exit code 2.
    """
    from ..usd.schema import environment, environment_paths

    values = environment()
    if form == "json":
        echo_json({"variables": values, "prepend": environment_paths()})
        return
    line = _csh if form == "csh" else _sh
    for name, value in values.items():
        click.echo(line(name, value))
