"""Benchmark of the interactive editor: slider move to new preview on screen, in a real browser.

``usdbrdf edit STAGE --no-browser`` runs in a child process on a synthetic fitted stage (the
red plastic, its GGX fit authored from the generator's parameters); headless Chromium, driven
through Selenium and chromedriver, opens the printed URL and moves the roughness slider. The
page itself times each move (``performance.now()``): from the ``input`` event's time stamp to
the new edited image decoded (``img.decode()``) after the preview's reply, and keeps the figures
in ``window.editorLatency``. Two figures per preview size: isolated moves (each after the page
has settled, verdict and slice included) and a drag (an input every 16 ms; each new image
counts from the earliest input it is the first to show, the longest any of them waited). The
naive baseline, timed in the same page: a preview request that carries the verdict (as the
page asked before the verdict had a request of its own), to its edited image decoded. The
median and p95 are reported with the machine's load average (the machine may be shared).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..errors import OutputError
from . import Case, Result

#: Preview sizes measured (the editor's default and its largest).
SIZES = (192, 512)
#: Target for the median slider-to-screen latency at the default size, in seconds.
TARGET_S = 0.100
CHROME_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--window-size=1400,1000")
#: Seconds to wait for the page (the first preview compiles shaders and loads the table).
PAGE_TIMEOUT = 180.0


def _stage(folder: Path) -> Path:
    """A stage with one measured material and a GGX fit (the generator's own parameters)."""
    from ..fit import Fit
    from ..measured.synthetic import SYNTHETIC_MATERIALS, synthetic_merl
    from ..usd import author as A
    from ..usd.build import build_demo_asset
    from ..usd.stage import file_stat, get_material, open_stage

    truth = SYNTHETIC_MATERIALS["red_plastic"]
    table, _ = synthetic_merl(seed=0, preset="red_plastic")
    path = table.save(folder / "red_plastic.binary")
    stage_path = build_demo_asset(folder / "asset", {"red_plastic": path})
    stage = open_stage(stage_path)
    m = get_material(stage, "/World/Looks/red_plastic")
    sha = m.sha256()
    params = {k: truth[k] for k in ("diffuse", "specular", "roughness")}
    fit = Fit(model="ggx", metric="log", params=params, errors={"log": 0.01}, samples=0,
              seconds=0.0, measured_sha256=sha)
    with A.editing(stage):
        A.write_measured_sha(m.prim, sha, file_stat(m.require_file()))
        A.write_fit(m.prim, fit, sha)
    return Path(stage_path)


def _browser(profile: str):
    chromium = next(filter(None, map(shutil.which, ("chromium", "chromium-browser",
                                                    "google-chrome"))), None)
    driver = shutil.which("chromedriver")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        webdriver = None
    if chromium is None or driver is None or webdriver is None:
        raise OutputError("bench --area editor needs chromium and chromedriver on PATH (Debian: "
                          "apt-get install chromium chromium-driver) and selenium (pip install "
                          f"selenium); found chromium={chromium}, chromedriver={driver}, "
                          f"selenium={'yes' if webdriver else 'no'}")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    return webdriver.Chrome(service=Service(driver), options=options)


def _editor(stage: Path) -> tuple[subprocess.Popen, str]:
    """``usdbrdf edit STAGE --no-browser`` in a child process and the URL it prints."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from brdf_usd.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", "edit", str(stage), "--no-browser"],
                            stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + PAGE_TIMEOUT
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("usdbrdf editor: "):
            return proc, line.split()[2]
    proc.kill()
    proc.wait()
    raise OutputError("bench --area editor: `usdbrdf edit STAGE --no-browser` printed no URL")


def _settled(driver) -> bool:
    return driver.execute_script(
        "return document.body.dataset.preview === 'fresh' && "
        "+(document.body.dataset.checkSeq || 0) > 0")


def _wait(driver, condition, timeout: float = PAGE_TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not condition(driver):
        if time.monotonic() > deadline:
            raise OutputError("bench --area editor: the page did not settle in "
                              f"{timeout:g} s")
        time.sleep(0.005)


#: Moves the roughness slider to arguments[0] as a user's drag does (an ``input`` event).
_MOVE = ("const s = document.getElementById('p-roughness'); s.value = arguments[0]; "
         "s.dispatchEvent(new Event('input', {bubbles: true}));")
_COUNT = "return window.editorLatency.length"


def _isolated(driver, moves: int) -> list[float]:
    """Latencies (s) of ``moves`` single moves, each after the page settled."""
    driver.execute_script("window.editorLatency = []")
    for i in range(moves):
        _wait(driver, _settled)
        n = driver.execute_script(_COUNT)
        driver.execute_script(_MOVE, 300 + (i % 2) * 200 + i % 7)
        _wait(driver, lambda d, n=n: d.execute_script(_COUNT) > n, 60.0)
    return [v / 1e3 for v in driver.execute_script("return window.editorLatency")]


def _drag(driver, seconds: float) -> list[float]:
    """Latencies (s) of the previews a drag shows (an input every 16 ms for ``seconds``)."""
    _wait(driver, _settled)
    driver.execute_script("window.editorLatency = []")
    driver.execute_script(
        "const s = document.getElementById('p-roughness'); let i = 0; const n = arguments[0];"
        "const t = setInterval(() => { s.value = 300 + (i * 7) % 400; "
        "s.dispatchEvent(new Event('input', {bubbles: true})); if (++i >= n) clearInterval(t); },"
        " 16);", int(seconds / 0.016))
    time.sleep(seconds)
    _wait(driver, _settled)
    return [v / 1e3 for v in driver.execute_script("return window.editorLatency")]


#: The naive baseline, in the page: one preview request that carries the verdict (the page's
#: way before the verdict had its request of its own), its edited image decoded.
_INLINE = """
const done = arguments[arguments.length - 1];
const state = JSON.parse(JSON.stringify(window.editorState()));
state.set.roughness = arguments[0];
const t0 = performance.now();
fetch('/api/preview', {method: 'POST', headers: {'Content-Type': 'application/json'},
                       body: JSON.stringify({...state, verdict: true, size: arguments[1]})})
  .then((r) => r.json()).then((r) => { const img = new Image(); img.src = r.images.edited;
    return img.decode(); }).then(() => done(performance.now() - t0), (e) => done(-1));
"""


def _inline(driver, moves: int, size: int) -> list[float]:
    """Latencies (s) of the baseline: previews with the verdict inline, from the page."""
    _wait(driver, _settled)
    out = []
    for i in range(moves):
        ms = driver.execute_async_script(_INLINE, 0.2 + 0.01 * (i % 9), size)
        if ms < 0:
            raise OutputError("bench --area editor: the baseline preview failed")
        out.append(ms / 1e3)
    return out


def _p95(values: list[float]) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, round(0.95 * (len(v) - 1)))]


def _latency(repeats: int) -> list[Result]:
    folder = Path(tempfile.mkdtemp(prefix="usdbrdf-bench-editor-"))
    profile = tempfile.mkdtemp(prefix="usdbrdf-chromium-")
    proc = driver = None
    out = []
    try:
        stage = _stage(folder)
        proc, url = _editor(stage)
        driver = _browser(profile)
        moves = max(10, 3 * repeats)
        for size in SIZES:
            driver.get(url if size == 192 else f"{url}&size={size}")
            _wait(driver, _settled)
            _isolated(driver, 3)  # the renderer of this size, the caches: outside the timing
            driver.set_script_timeout(120)
            base = statistics.median(_inline(driver, max(5, moves // 2), size))
            for label, times in (("slider move", _isolated(driver, moves)),
                                 ("during a drag", _drag(driver, 2.0))):
                load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
                note = (f"headless Chromium, input event -> new image decoded; baseline: a "
                        f"preview request with the verdict inline; p95 "
                        f"{_p95(times) * 1e3:.0f} ms over {len(times)}; load average "
                        f"{load:.2f} on {os.cpu_count()} CPUs")
                out.append(Result(
                    f"editor {label} -> new preview on screen ({size} px)",
                    statistics.median(times), TARGET_S if size == 192 and label ==
                    "slider move" else None, base if label == "slider move" else None,
                    len(times), note,
                    {"p95_ms": round(_p95(times) * 1e3, 3), "size": size,
                     "load_average": round(load, 2)}))
    finally:
        if driver is not None:
            with contextlib.suppress(Exception):
                driver.quit()
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        shutil.rmtree(profile, ignore_errors=True)
        shutil.rmtree(folder, ignore_errors=True)
    return out


CASES = [Case("editor latency", _latency)]
