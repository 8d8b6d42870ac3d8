"""The editor's publisher: :func:`brdf_usd.usd.publish.publish` in a child process.

A publish takes seconds and renders its previews in an OpenGL context of its own, which is
current only in the thread that made it (the editor answers each request on a thread of its
own); so ``python -m brdf_usd.editor.publish_worker STAGE`` runs it apart, and the editor's
previews go on meanwhile. The child writes one JSON object on its original stdout:
``{"ok", "report", "error", "error_type"}`` (``report``: the publish report's ``to_dict()``;
``error``: the message of the package error that stopped it, e.g. the gate's); anything else
it prints goes to stderr.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from ..errors import BrdfUsdError, OutputError
from ..files import jsonable

#: Seconds a publish may take before the child is stopped.
PUBLISH_TIMEOUT = 900.0


def publish_report(stage_path: str) -> dict:
    """Publish ``stage_path`` here: ``{"ok", "report", "error", "error_type"}``."""
    from ..usd.publish import publish

    try:
        report = publish(stage_path)
    except BrdfUsdError as exc:
        return {"ok": False, "report": None, "error": str(exc),
                "error_type": type(exc).__name__}
    return {"ok": bool(report.ok), "report": report.to_dict(), "error": None,
            "error_type": None}


def publish_in_child(stage_path: str, timeout: float = PUBLISH_TIMEOUT) -> dict:
    """:func:`publish_report` of ``stage_path`` in a child process; :class:`OutputError` when
    the child fails without a report."""
    proc = subprocess.Popen([sys.executable, "-m", __name__, str(stage_path)],
                            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise OutputError(f"publish of {stage_path} took over {timeout:g} s; stopped") from None
    try:
        reply = json.loads(out)
    except ValueError:
        reply = None
    if proc.returncode != 0 or not isinstance(reply, dict):
        raise OutputError(f"publish of {stage_path} failed (the publisher exited with code "
                          f"{proc.returncode}; its messages are on the editor's stderr)")
    return reply


def main() -> None:
    """The child: the reply on the original stdout; anything else printed goes to stderr."""
    out = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    if len(sys.argv) != 2:
        sys.exit("usage: python -m brdf_usd.editor.publish_worker STAGE")
    try:
        reply = publish_report(sys.argv[1])
    except KeyboardInterrupt:  # Ctrl-C at the editor's terminal: publish leaves no version
        sys.exit(130)
    out.write(json.dumps(reply, default=jsonable, allow_nan=False))
    out.close()


if __name__ == "__main__":
    main()
