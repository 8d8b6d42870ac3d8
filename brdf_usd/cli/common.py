"""Shared CLI helpers: output, parameter parsing, progress, and stage-or-file dispatch."""

from __future__ import annotations

import contextlib
import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from ..errors import ParameterValueError
from ..files import jsonable

USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")


def one_line(text: str) -> str:
    """``text`` with newlines and other control characters escaped (``\\n``), so that a message
    naming a file called ``"a\\nb"`` still prints as one line."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in str(text))


#: USD's note of where a stage was opened, dropped from diagnostics folded into one line.
_INSTANTIATING = re.compile(r"\s*\(instantiating stage on stage @.*\)\s*$")


@contextlib.contextmanager
def usd_diagnostics() -> Iterator[list[str]]:
    """Collect USD's warnings and status messages (TF diagnostics) instead of letting usd-core
    print them to stderr as they happen; the list is filled when the block ends.

    The CLI prints them after its output (``usdbrdf: warning: ...``) or folds them into its
    one error line, so nothing is printed above ``usdbrdf: error:``.
    """
    messages: list[str] = []
    delegates: list = []

    def install() -> None:  # with pxr loaded: at once, else when a command first loads it
        from pxr import UsdUtils

        delegates.append(UsdUtils.CoalescingDiagnosticDelegate())

    from .._imports import cancel, when_imported

    when_imported("pxr", install)
    try:
        yield messages
    finally:
        cancel("pxr", install)  # a command that never loaded USD leaves no delegate behind
        for delegate in delegates:
            for d in delegate.TakeUncoalescedDiagnostics():
                text = _INSTANTIATING.sub("", str(d.commentary)).strip()
                if text and f"USD: {text}" not in messages:
                    messages.append(f"USD: {text}")
        delegates.clear()


def oiio_pending() -> list[str]:
    """OpenImageIO's pending global error, taken (so that OIIO does not print it at exit)."""
    oiio = sys.modules.get("OpenImageIO")
    text = oiio.geterror() if oiio is not None and hasattr(oiio, "geterror") else ""
    return [f"OpenImageIO: {' '.join(text.split())}"] if text else []


def is_stage(path: str | Path) -> bool:
    """True when ``path`` names a USD stage (by extension)."""
    return Path(path).suffix.lower() in USD_EXTENSIONS


def echo_json(data: Any) -> None:
    """Print machine-readable output (the ``--json`` contract)."""
    click.echo(json.dumps(data, indent=2, sort_keys=False, default=jsonable))


def parse_assignments(items: tuple[str, ...], flag: str = "--set") -> dict[str, str]:
    """``NAME=VALUE`` strings to a dict; a malformed item names itself and the flag."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ParameterValueError(f"{flag} {item!r}: expected NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def parse_value(text: str, name: str) -> float | tuple[float, ...]:
    """``0.3`` -> 0.3 and ``0.9,0.6,0.2`` -> a tuple; the error names the parameter."""
    try:
        parts = [float(p) for p in text.split(",")]
    except ValueError:
        raise ParameterValueError(
            f"parameter {name!r}: {text!r} is not a number or a comma-separated colour"
        ) from None
    return parts[0] if len(parts) == 1 else tuple(parts)


def parse_offset(text: str, flag: str, name: str) -> float:
    """``+60`` -> 60.0 (a colour offset of ``--hue``/``--saturation``/``--lightness``); the
    error names the flag and the parameter."""
    try:
        return float(str(text).strip())
    except ValueError:
        raise ParameterValueError(f"{flag} {name}={text!r}: not a number") from None


def parse_request(sets: dict[str, str], hue: dict[str, str], saturation: dict[str, str],
                  lightness: dict[str, str]) -> dict:
    """The edit flags' text as the numbers :func:`brdf_usd.edit.edit_request` takes:
    ``{"set": {name: value}, "hue": ..., "saturation": ..., "lightness": ...}``."""
    out: dict = {"set": {name: parse_value(str(text), name) for name, text in sets.items()}}
    for flag, items in (("hue", hue), ("saturation", saturation), ("lightness", lightness)):
        out[flag] = {name: parse_offset(text, f"--{flag}", name) for name, text in items.items()}
    return out


def parse_blend(text: str | None) -> float | str:
    """``--blend``: ``auto`` or a number in [0, 1], 0 when not given
    (:func:`brdf_usd.edit.check_blend`; the error names the flag)."""
    from ..edit import check_blend

    if text is None:
        return 0.0
    try:
        return check_blend(text)
    except ParameterValueError as exc:
        raise ParameterValueError(f"--{exc}") from None


def format_params(params: dict, indent: str = "  ") -> str:
    """Parameters one per line, colours as r, g, b."""
    lines = []
    for name, value in params.items():
        if isinstance(value, (tuple, list)):
            text = ", ".join(f"{v:.4g}" for v in value)
        else:
            text = f"{value:.4g}"
        lines.append(f"{indent}{name:<10} {text}")
    return "\n".join(lines)


def echo_verdict(report, what: str = "the edited measurement") -> None:
    """Print a :func:`brdf_usd.physics.verdict`: one line, then one per problem."""
    state = "plausible" if report.ok else "NOT plausible"
    albedo = ", ".join(f"{v:.3f}" for v in report.max_albedo)
    rec = "" if report.reciprocity_error is None else (
        f", reciprocity error {report.reciprocity_error:.3f} (limit "
        f"{report.reciprocity_tolerance:.3g})")
    click.echo(f"{what} is {state}: max albedo {albedo} (limit {report.albedo_tolerance:g})"
               f"{rec}")
    for line in report.messages:
        click.echo(f"  {line}")
