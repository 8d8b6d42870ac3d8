"""Shared CLI helpers: output, parameter parsing, progress, and stage-or-file dispatch."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from ..errors import ParameterValueError
from ..files import jsonable

USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")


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


def progress(iterable, total: int | None = None, desc: str = ""):
    """A progress bar on a terminal (stderr), silent when piped."""
    if not sys.stderr.isatty():
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, leave=False, file=sys.stderr)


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
