"""The ``usdbrdf`` command line: one module per subcommand, loaded only when used.

Bad input raises :class:`~brdf_usd.errors.BrdfUsdError`; :func:`main` turns it into one line on
stderr and exit code 2, never a traceback. So does a missing optional extra (``usdbrdf preview``
without moderngl names the ``preview`` extra). Diagnostics go through :mod:`logging` (logger
``brdf_usd``) to stderr: ``-v`` shows INFO, ``-vv`` DEBUG, ``-q`` warnings and errors only and
no progress bars.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator
from importlib import import_module

import click

from .. import _progress
from .._extras import missing_extra
from ..errors import BrdfUsdError

log = logging.getLogger(__name__)

#: subcommand -> (module, one-line summary shown by ``usdbrdf --help``)
COMMANDS = {
    "fit": "Fit an analytic model to a measured file or every measured material of a stage.",
    "edit": "Edit fitted parameters and carry the edit into the measured data.",
    "publish": "Regenerate edited tables, previews and fallbacks of a stage (Pyblish stages).",
    "preview": "Render GLSL previews of measured, fitted and edited materials.",
    "validate": "Check plausibility (albedo, reciprocity) of a file or a stage.",
    "inspect": "Describe a measured file or the measured materials of a stage.",
    "convert": "Convert between measured formats (RGL <-> MERL, MERL -> MERL, RGL -> RGL).",
    "render": "Path-trace a measured file on the preview sphere with Mitsuba 3 (reference).",
    "interpolate": "Interpolate two measured materials through their fits (t=0 is A, t=1 is B).",
    "db": "The material library (one USD stage): build, add, list, nearest, large edits.",
    "demo": "Build a small asset, fit, edit, publish and preview it: the main job end to end.",
    "env": "Print the variables other processes need to see the usdBrdf schemas and shaders.",
    "bench": "Measure the performance figures (medians, ratios to naive baselines).",
    "warm": "Compile every kernel once (after install, in a container build): no compile later.",
}


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use, keeping start-up fast."""

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        try:
            module = import_module(f"brdf_usd.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"brdf_usd.cli.{name}":
                return None
            extra = missing_extra(exc, f"{ctx.command_path} {name}")
            if extra is None:
                raise
            raise extra from exc
        return module.command

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (ImportError, BrdfUsdError) as exc:  # a missing extra: name it, one line
            extra = missing_extra(exc, " ".join(filter(None, (ctx.command_path,
                                                              ctx.invoked_subcommand))))
            if extra is None:
                raise
            raise extra from exc

    def format_commands(self, ctx, formatter):
        rows = [(name, summary) for name, summary in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="brdf_usd", prog_name="usdbrdf")
@click.option("-v", "--verbose", count=True,
              help="Show what is done on stderr: -v INFO, -vv DEBUG (with tracebacks).")
@click.option("-q", "--quiet", is_flag=True,
              help="Warnings and errors only on stderr, and no progress bars.")
def cli(verbose: int, quiet: bool) -> None:
    """usdbrdf: fit, edit, publish and preview measured BRDFs referenced from USD stages.

    \b
    Example:
      usdbrdf demo /tmp/demo          # the whole job on a built-in asset
      usdbrdf fit gold.binary --model ggx --metric log --json
      usdbrdf -v fit shot.usda        # and say what is read, fitted and written
    """
    if verbose and quiet:
        raise click.UsageError("-q/--quiet and -v/--verbose exclude each other")
    level = logging.DEBUG if verbose > 1 else logging.INFO if verbose else logging.WARNING
    _StderrHandler.install(level)
    if quiet:
        _progress.set_enabled(False)


class _StderrHandler(logging.Handler):
    """Log records of ``brdf_usd`` as ``usdbrdf: info: ...`` lines on the current stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        from .common import one_line

        try:
            where = f" [{record.name}]" if self.level <= logging.DEBUG else ""
            text = one_line(f"usdbrdf: {record.levelname.lower()}{where}: {record.getMessage()}")
            if record.exc_info:
                text += "\n" + logging.Formatter().formatException(record.exc_info)
            click.echo(text, err=True)
        except Exception:  # pragma: no cover - logging's own contract: never raise
            self.handleError(record)

    @classmethod
    def install(cls, level: int) -> None:
        """One handler on the ``brdf_usd`` logger at ``level`` (replacing an earlier one)."""
        package = logging.getLogger("brdf_usd")
        for handler in [h for h in package.handlers if isinstance(h, cls)]:
            package.removeHandler(handler)
        package.addHandler(cls(level))
        package.setLevel(level)


@contextlib.contextmanager
def _output_scope() -> Iterator[None]:
    """Restore the ``brdf_usd`` logger and the progress-bar switch after one run of
    :func:`main` (it may run in-process, more than once: tests, a DCC's Python)."""
    package = logging.getLogger("brdf_usd")
    saved = package.level, list(package.handlers), _progress._enabled
    try:
        yield
    finally:
        package.setLevel(saved[0])
        package.handlers[:] = saved[1]
        _progress.set_enabled(saved[2])


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, turning package errors into one stderr line and exit code 2.

    USD's own diagnostics (and OpenImageIO's pending error) are collected meanwhile: printed
    after the output as ``usdbrdf: warning:`` lines, or folded into the error line, never
    above it.
    """
    from .common import oiio_pending, usd_diagnostics

    with _output_scope():
        with usd_diagnostics() as notes:
            code, error = _run(argv)
            _finish_writes()
        notes += oiio_pending()
        if error is not None:
            if notes:
                more = f"; {len(notes) - 1} more" if len(notes) > 1 else ""
                error += f" [{notes[0]}{more}]"
            _say(f"usdbrdf: error: {error}")
        else:
            for note in notes:
                _say(f"usdbrdf: warning: {note}")
    return code


def _finish_writes() -> None:
    """Wait for the array cache's writes in progress (:func:`brdf_usd._array_cache.flush`),
    so that their warnings come as ``usdbrdf: warning:`` lines before the command ends."""
    cache = sys.modules.get("brdf_usd._array_cache")  # never loaded: nothing to wait for
    if cache is not None:
        cache.flush()


def _say(line: str) -> None:
    from .common import one_line

    click.echo(one_line(line), err=True)


def _run(argv: list[str] | None) -> tuple[int, str | None]:
    """Run the CLI; (exit code, the error line's message or None)."""
    try:
        cli.main(args=argv, prog_name="usdbrdf", standalone_mode=False)
    except click.exceptions.NoArgsIsHelpError as exc:  # `usdbrdf` alone: the usage, not an error
        click.echo(exc.ctx.get_help())
        return 0, None
    except BrdfUsdError as exc:
        log.debug("the error's traceback (-vv)", exc_info=True)
        return 2, str(exc)
    except click.exceptions.Abort as exc:  # click's form of Ctrl-C (or a prompt left with EOF)
        interrupted = isinstance(exc.__context__, KeyboardInterrupt)
        _say("usdbrdf: interrupted" if interrupted else "usdbrdf: aborted")
        return 130, None
    except click.UsageError as exc:  # bad arguments: one line too, with where to look
        where = f"{exc.ctx.command_path} --help" if exc.ctx else "usdbrdf --help"
        return 2, f"{exc.format_message()} (see '{where}')"
    except click.ClickException as exc:
        return exc.exit_code, exc.format_message()
    except click.exceptions.Exit as exc:
        return exc.exit_code, None
    except SystemExit as exc:  # a command's own exit code (e.g. validate: 1 = not plausible)
        return (exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)), None
    except KeyboardInterrupt:
        _say("usdbrdf: interrupted")
        return 130, None
    return 0, None


def run() -> None:
    """The ``usdbrdf`` script: :func:`main`'s exit code; Ctrl-C anywhere is one line, 130.

    The process keeps freed memory for reuse (:func:`brdf_usd._memory.tune_malloc`) and asks
    for no huge pages (:func:`~brdf_usd._memory.no_huge_pages`): a one-shot command otherwise
    spends much of its time faulting in fresh pages."""
    from .._memory import no_huge_pages, tune_malloc

    tune_malloc()
    no_huge_pages()
    try:
        code = main()
    except KeyboardInterrupt:  # between the commands' own handling (start-up, USD notes)
        _say("usdbrdf: interrupted")
        code = 130
    sys.exit(code)
