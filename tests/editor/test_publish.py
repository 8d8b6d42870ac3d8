"""``POST /api/publish`` over a real server: the publish pipeline's own report, the gate's
message when an edit fails it, one publish at a time, previews answered meanwhile."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from .conftest import GOLD, Client

IMPLAUSIBLE = {"prim": GOLD, "set": {"diffuse": [0.9, 0.9, 0.9]}}  # reflects more than it gets
PLAUSIBLE = {"prim": GOLD, "set": {"diffuse": [0.0, 0.0, 0.0]}, "hue": {"specular": 30}}


def _published(stage: Path) -> list[str]:
    out = stage.parent / "published"
    return sorted(p.name for p in out.rglob("*") if p.is_file()) if out.exists() else []


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_publish_reports_the_gate_failure_then_publishes_a_plausible_edit(gold_copy):
    from brdf_usd.editor import EditorServer

    with EditorServer(str(gold_copy), size=32) as server:
        c = Client(server.url)
        assert c.post("/api/save", IMPLAUSIBLE)[0] == 200
        status, r = c.post("/api/publish")
        assert status == 200 and r["ok"] is False and r["report"] is None
        # the gate names the material and why, as `usdbrdf publish` does
        assert GOLD in r["error"] and "the edited measurement" in r["error"], r["error"]
        assert r["error_type"] == "ValidationError"
        assert _published(gold_copy) == []  # stopped before writing anything

        assert c.post("/api/save", PLAUSIBLE)[0] == 200
        status, r = c.post("/api/publish")
        assert status == 200 and r["ok"] is True and r["error"] is None, r
        report = r["report"]
        assert report["ok"] is True and report["stage"] == str(gold_copy)
        assert [m["material"] for m in report["materials"]] == [GOLD]
        gold = report["materials"][0]
        assert gold["edited"] is True
        written = [Path(p) for p in report["written"]]
        assert written and all(p.is_file() for p in written)
        assert {p.name for p in written} <= set(_published(gold_copy))


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_a_publish_does_not_hold_up_previews_and_a_second_one_waits_its_turn(gold_copy):
    from brdf_usd.editor import EditorServer

    with EditorServer(str(gold_copy), size=32) as server:
        c = Client(server.url)
        assert c.post("/api/save", PLAUSIBLE)[0] == 200
        assert c.post("/api/preview", {"prim": GOLD, "verdict": False})[0] == 200  # warm
        done: dict = {}

        def publish():
            done["reply"] = c.post("/api/publish")
            done["at"] = time.perf_counter()

        worker = threading.Thread(target=publish)
        worker.start()
        try:
            deadline = time.monotonic() + 30
            while not server._publishing.locked() and time.monotonic() < deadline:
                time.sleep(0.005)
            assert server._publishing.locked()
            status, second = c.post("/api/publish")
            assert status == 409 and "already running" in second["error"]
            status, p = c.post("/api/preview", {"prim": GOLD, "hue": {"specular": 60},
                                                "verdict": False})
            answered = time.perf_counter()
            assert status == 200 and p["images"]["edited"]
        finally:
            worker.join(120)
        assert done["reply"][0] == 200 and done["reply"][1]["ok"], done
        assert answered < done["at"]  # the preview came back while the publish still ran
