"""GLSL sources: the shared files of ``glsl/`` put together by a tiny ``#include`` resolver.

``#include "name.glsl"`` pastes a file of the folder once per program (later includes of the same
file are dropped); ``#include NAME`` pastes the file an alias maps ``NAME`` to (the model of a
program). Defines go right after the ``#version`` line. Compiled programs are cached per context
and variant, so switching models or what is shaded compiles once.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

from ..errors import RenderError, choices

_INCLUDE = re.compile(r'^\s*#\s*include\s+(?:"([^"]+)"|([A-Za-z_]\w*))\s*$')


@cache
def source(name: str) -> str:
    """The text of one file of ``glsl/``; an unknown name lists the files there."""
    folder = resources.files("brdf_usd.render") / "glsl"
    path = folder / name
    if not path.is_file():
        ext = (".glsl", ".frag", ".vert")
        valid = sorted(p.name for p in folder.iterdir() if p.name.endswith(ext))
        raise RenderError(f"GLSL source {name!r} not found; valid sources: {choices(valid)}")
    return path.read_text(encoding="utf-8")


def resolve(
    name: str,
    defines: dict[str, object] | None = None,
    aliases: dict[str, str] | None = None,
) -> str:
    """Full source of ``name`` with its includes pasted in and ``defines`` after ``#version``."""
    aliases = aliases or {}
    seen: set[str] = set()

    def expand(file: str, stack: tuple[str, ...]) -> list[str]:
        if file in stack:
            raise RenderError(f"GLSL include cycle: {' -> '.join((*stack, file))}")
        if file in seen:
            return []
        seen.add(file)
        out = []
        for line in source(file).splitlines():
            m = _INCLUDE.match(line)
            if not m:
                out.append(line)
                continue
            target = m.group(1)
            if target is None:
                alias = m.group(2)
                if alias not in aliases:
                    raise RenderError(
                        f"{file}: #include {alias} has no file; valid aliases: {choices(aliases)}"
                    )
                target = aliases[alias]
            out.extend(expand(target, (*stack, file)))
        return out

    lines = expand(name, ())
    if not lines or not lines[0].startswith("#version"):
        raise RenderError(f"GLSL source {name!r} must start with a #version line")
    head = [f"#define {k} {'' if v is None else v}".rstrip() for k, v in (defines or {}).items()]
    return "\n".join([lines[0], *head, *lines[1:]]) + "\n"


def program(ctx, vertex: str, fragment: str, defines=None, aliases=None):
    """A compiled program, cached on the context by its sources, defines and aliases."""
    key = (vertex, fragment, tuple(sorted((defines or {}).items())),
           tuple(sorted((aliases or {}).items())))
    cache = ctx.extra.setdefault("brdf_usd_programs", {}) if isinstance(ctx.extra, dict) else None
    if cache is None:
        cache = {}
        ctx.extra = {"brdf_usd_programs": cache}
    prog = cache.get(key)
    if prog is None:
        vs = resolve(vertex, defines, aliases)
        fs = resolve(fragment, defines, aliases)
        try:
            prog = ctx.program(vertex_shader=vs, fragment_shader=fs)
        except Exception as exc:  # moderngl raises plain Errors with the compiler log
            raise RenderError(f"shader {fragment} ({dict(defines or {})}) failed: {exc}") from None
        cache[key] = prog
    return prog
