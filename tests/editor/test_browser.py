"""The editor in a real browser: headless Chromium driven by Selenium through chromedriver.

Loads the page, drags the specular hue slider, waits for the preview to refresh, clicks Save,
then checks with pxr that the stage's edits layer holds the hue delta and that the asset's own
layers are untouched. Skips, saying what is missing, without Chromium, chromedriver or
Selenium (Debian: ``apt-get install chromium chromium-driver``; ``pip install selenium``).
Set ``BRDF_USD_EDITOR_SCREENSHOT=path.png`` to keep the screenshot it takes.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from .conftest import GOLD

CHROME_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--window-size=1200,1000")


def _browser():
    chromium = next(filter(None, map(shutil.which, ("chromium", "chromium-browser",
                                                    "google-chrome"))), None)
    driver = shutil.which("chromedriver")
    if chromium is None or driver is None:
        pytest.skip("headless browser test needs chromium and chromedriver on PATH (Debian: "
                    "apt-get install chromium chromium-driver); found "
                    f"chromium={chromium}, chromedriver={driver}")
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="headless browser test needs selenium (pip install selenium)")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="usdbrdf-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    return webdriver.Chrome(service=Service(driver), options=options), profile


@pytest.fixture
def browser():
    driver, profile = _browser()
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def test_hue_drag_refreshes_the_preview_and_save_writes_the_delta_to_the_edits_layer(
        browser, stage_copy, tmp_path):
    from pxr import Sdf
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from brdf_usd.editor import EditorServer

    asset_layers = [stage_copy.parent / "asset" / n for n in ("looks.usda", "geo.usda")]
    before = {p: p.read_bytes() for p in [*asset_layers, stage_copy]}
    wait = WebDriverWait(browser, 60)
    body = lambda: browser.find_element(By.TAG_NAME, "body")  # noqa: E731

    def fresh_after(n: int) -> bool:
        b = body()
        return int(b.get_attribute("data-preview-seq") or 0) > n and (
            b.get_attribute("data-preview") == "fresh")

    with EditorServer(str(stage_copy), material=GOLD, size=128) as server:
        browser.get(server.url)
        wait.until(lambda _: fresh_after(0))
        seq = int(body().get_attribute("data-preview-seq"))
        first = browser.find_element(By.ID, "img-edited").get_attribute("src")
        assert first.startswith("data:image/png;base64,")
        assert browser.find_element(By.ID, "material-title").text == GOLD
        assert browser.find_element(By.ID, "save").get_attribute("disabled")  # nothing to save

        hue = browser.find_element(By.ID, "hue-specular")
        label = browser.find_element(By.CSS_SELECTOR, "label[for='hue-specular']")
        assert "hue" in label.text
        assert float(hue.get_attribute("value")) == 0.0
        ActionChains(browser).click_and_hold(hue).move_by_offset(
            hue.size["width"] // 4, 0).release().perform()
        wait.until(lambda _: fresh_after(seq))
        degrees = float(hue.get_attribute("value"))
        assert 30.0 < degrees <= 180.0
        assert browser.find_element(By.ID, "img-edited").get_attribute("src") != first
        assert browser.find_element(By.ID, "hue-specular-out").text == f"{round(degrees)}°"
        assert "plausible" in browser.find_element(By.ID, "verdict").text

        shot = Path(os.environ.get("BRDF_USD_EDITOR_SCREENSHOT") or tmp_path / "editor.png")
        assert browser.save_screenshot(str(shot))

        browser.find_element(By.ID, "save").click()
        wait.until(lambda _: body().get_attribute("data-saved") == "1")
        assert "saved to" in browser.find_element(By.ID, "save-state").text
        assert not browser.find_element(By.ID, "error").is_displayed()

    # the hue delta is in the edits layer on disk, and only there
    edits = Sdf.Layer.OpenAsAnonymous(str(stage_copy.with_name("shot.edits.usda")))
    spec = edits.GetAttributeAtPath(f"{GOLD}.brdf:edit:specular")
    assert spec is not None and tuple(spec.default) == pytest.approx((degrees, 0.0, 0.0))
    assert edits.GetAttributeAtPath(f"{GOLD}.brdf:edit:model").default == "ggx"
    assert {p: p.read_bytes() for p in before} == before
    looks = Sdf.Layer.OpenAsAnonymous(str(asset_layers[0]))
    assert looks.GetAttributeAtPath("/Looks/gold.brdf:edit:specular") is None
