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


def _page(browser):
    """Helpers over the page: its body's data attributes and a wait for the next fresh view."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    wait = WebDriverWait(browser, 90)

    def data(name: str) -> str | None:
        return browser.find_element(By.TAG_NAME, "body").get_attribute(f"data-{name}")

    def settled_after(n: int) -> int:
        """Wait until the verdict (the second request) of a state after check ``n`` arrived."""
        wait.until(lambda _: int(data("check-seq") or 0) > n and data("preview") == "fresh")
        return int(data("check-seq"))

    return wait, data, settled_after


def test_undo_and_redo_step_over_committed_changes_with_buttons_and_keys(browser, stage_copy):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    from brdf_usd.editor import EditorServer

    wait, data, settled_after = _page(browser)
    find = lambda i: browser.find_element(By.ID, i)  # noqa: E731

    def keys(*combo):
        browser.execute_script("document.activeElement && document.activeElement.blur()")
        chain = ActionChains(browser)
        for k in combo[:-1]:
            chain.key_down(k)
        chain.send_keys(combo[-1])
        for k in reversed(combo[:-1]):
            chain.key_up(k)
        chain.perform()

    with EditorServer(str(stage_copy), material=GOLD, size=64) as server:
        browser.get(server.url)
        n = settled_after(0)
        first = find("img-edited").get_attribute("src")
        assert data("history") == "0/1" and find("undo").get_attribute("disabled")
        # offset sliders: 0 at the centre of the track, shown rounded
        for key in ("saturation", "lightness"):
            s = find(f"{key}-specular")
            lo, hi = float(s.get_attribute("min")), float(s.get_attribute("max"))
            assert lo == -hi and float(s.get_attribute("value")) == 0.0
            assert find(f"{key}-specular-out").text == "0.000"
        rough = find("num-roughness").get_attribute("value")
        assert len(rough.lstrip("0.").replace(".", "")) <= 3  # 3 significant digits

        # a drag of several moves is one step
        hue = find("hue-specular")
        chain = ActionChains(browser).click_and_hold(hue)
        for _ in range(3):
            chain.move_by_offset(hue.size["width"] // 12, 0)
        chain.release().perform()
        n = settled_after(n)
        degrees = float(hue.get_attribute("value"))
        assert degrees > 20 and data("history") == "1/2"
        dragged = find("img-edited").get_attribute("src")
        assert dragged != first
        # a value typed in is one step
        num = find("num-roughness")
        num.clear()
        num.send_keys("0.15", Keys.TAB)
        n = settled_after(n)
        assert data("history") == "2/3"

        find("undo").click()  # the button: the roughness comes back, the hue stays
        n = settled_after(n)
        assert data("history") == "1/3" and find("num-roughness").get_attribute("value") == rough
        assert float(hue.get_attribute("value")) == degrees
        assert find("img-edited").get_attribute("src") == dragged  # the same picture again
        keys(Keys.CONTROL, "z")  # back to the stored state: the first picture
        n = settled_after(n)
        assert data("history") == "0/3" and float(hue.get_attribute("value")) == 0.0
        assert find("img-edited").get_attribute("src") == first
        assert find("undo").get_attribute("disabled")
        keys(Keys.CONTROL, "y")
        n = settled_after(n)
        assert data("history") == "1/3" and float(hue.get_attribute("value")) == degrees
        keys(Keys.CONTROL, Keys.SHIFT, "z")
        n = settled_after(n)
        assert data("history") == "2/3"
        assert float(find("num-roughness").get_attribute("value")) == 0.15
        assert find("redo").get_attribute("disabled")

        find("save").click()  # saving keeps the history
        wait.until(lambda _: data("saved") == "1")
        assert data("history") == "2/3" and not find("undo").get_attribute("disabled")
        find("undo").click()
        n = settled_after(n)
        assert data("history") == "1/3" and find("save-state").text == "unsaved changes"

        # the views beside the spheres: the residual image and the four slice curves
        assert find("img-residual").get_attribute("src").startswith("data:image/png;base64,")
        curves = browser.find_elements(By.CSS_SELECTOR, "#slice polyline")
        assert [c.get_attribute("data-curve") for c in curves] == [
            "measured", "fit", "edited_fit", "edited"]
        assert all(len(c.get_attribute("points").split()) == 179 for c in curves)
        # the other residual is a view: a new image, no step in the history
        residual = find("img-residual").get_attribute("src")
        from selenium.webdriver.support.ui import Select

        Select(find("residual")).select_by_value("edit")
        n = settled_after(n)
        assert find("img-residual").get_attribute("src") != residual
        assert data("history") == "1/3"
        assert not find("error").is_displayed()


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_publish_shows_it_is_busy_then_the_gate_message_and_then_the_report(browser,
                                                                              gold_copy):
    from selenium.webdriver.common.by import By

    from brdf_usd.editor import EditorServer

    from .conftest import Client

    wait, data, settled_after = _page(browser)
    find = lambda i: browser.find_element(By.ID, i)  # noqa: E731
    with EditorServer(str(gold_copy), material=GOLD, size=64) as server:
        api = Client(server.url)
        assert api.post("/api/save", {"prim": GOLD, "set": {"diffuse": [0.9, 0.9, 0.9]}})[0] == 200
        browser.get(server.url)
        n = settled_after(0)
        find("publish").click()
        wait.until(lambda _: data("publish") == "busy")
        assert find("publish").get_attribute("disabled")
        assert "publishing" in find("publish-report").text
        # the page stays live meanwhile: a slider move gets its preview
        browser.execute_script(
            "const s = document.getElementById('hue-specular'); s.value = 90;"
            "s.dispatchEvent(new Event('input', {bubbles: true}));")
        n = settled_after(n)
        wait.until(lambda _: data("publish") in ("ok", "failed"))
        assert data("publish") == "failed"
        report = find("publish-report").text
        assert "publish FAILED" in report and GOLD in report
        assert "the edited measurement" in report
        errors = browser.find_elements(By.CSS_SELECTOR, "#publish-errors li")
        assert errors and all(e.is_displayed() for e in errors)

        assert api.post("/api/save", {"prim": GOLD, "set": {"diffuse": [0.0, 0.0, 0.0]}})[0] \
            == 200
        find("publish").click()
        alert = browser.switch_to.alert  # the hue move is not saved: publish what is stored
        assert "unsaved edit is not published" in alert.text
        alert.accept()
        wait.until(lambda _: data("published") == "2")
        assert data("publish") == "ok", find("publish-report").text
        items = [li.text for li in browser.find_elements(By.CSS_SELECTOR,
                                                         "#publish-materials li")]
        assert len(items) == 1 and items[0].startswith(GOLD)


def test_library_toggle_shows_the_choice_and_interpolation_sliders_reauthor_the_mix(
        browser, library_copy):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    from brdf_usd.editor import EditorServer
    from brdf_usd.usd.interpolate import stored_t
    from brdf_usd.usd.large_edit import read_choice
    from brdf_usd.usd.stage import get_material, open_stage

    from .conftest import LIB_GLOSSY, LIB_MIX, LIB_SATIN, MIX_T

    stage, library = library_copy
    wait, data, settled_after = _page(browser)
    find = lambda i: browser.find_element(By.ID, i)  # noqa: E731
    with EditorServer(str(stage), material=LIB_SATIN, size=64, library=str(library)) as server:
        browser.get(server.url)
        n = settled_after(0)
        assert find("library-box").is_displayed()
        assert find("library-path").text == str(library.resolve())
        assert not find("library").is_selected() and not find("applies-to").is_displayed()
        find("library").click()
        n = settled_after(n)
        assert "original is nearest" in find("choice").text  # the fit itself: no move
        num = find("num-roughness")
        num.clear()
        num.send_keys("0.12", Keys.TAB)
        n = settled_after(n)
        assert "glossy" in find("choice").text and "Save stores" in find("choice").text
        line = find("applies-to")
        if os.environ.get("BRDF_USD_EDITOR_SCREENSHOT"):
            shot = Path(os.environ["BRDF_USD_EDITOR_SCREENSHOT"])
            assert browser.save_screenshot(str(shot.with_name(f"{shot.stem}-lib{shot.suffix}")))
        assert line.is_displayed() and "publish applies this edit to" in line.text
        assert "glossy" in line.text and "own measurement" in line.text
        find("save").click()
        wait.until(lambda _: data("saved") == "1")
        assert find("stored-choice-row").is_displayed() and "glossy" in find("stored-choice").text
        held = open_stage(stage)
        assert read_choice(get_material(held, LIB_SATIN).prim).materials == ("glossy",)

        # the interpolated material: one t slider per parameter, from its stored t
        browser.find_element(By.CSS_SELECTOR, f"#materials button[data-prim='{LIB_MIX}']").click()
        wait.until(lambda _: find("material-title").text == LIB_MIX)
        n = settled_after(n)
        assert find("interp-box").is_displayed() and not find("library-box").is_displayed()
        sources = find("interp-sources").text
        assert LIB_SATIN in sources and LIB_GLOSSY in sources
        for name, t in MIX_T.items():
            assert float(find(f"t-{name}").get_attribute("value")) == pytest.approx(t, abs=0.01)
        assert not find("t-link").is_selected()
        assert find("param-roughness").get_attribute("disabled")  # the t sliders drive it
        rough = find("t-roughness")
        ActionChains(browser).click_and_hold(rough).move_by_offset(
            rough.size["width"] // 4, 0).release().perform()
        n = settled_after(n)
        t_r = float(rough.get_attribute("value"))
        assert t_r > 0.4
        assert float(find("t-specular").get_attribute("value")) == pytest.approx(0.7, abs=0.01)
        line = find("applies-to")
        assert line.is_displayed() and LIB_SATIN in line.text and LIB_GLOSSY in line.text
        assert "roughness" in find("interp-params").text
        if os.environ.get("BRDF_USD_EDITOR_SCREENSHOT"):
            shot = Path(os.environ["BRDF_USD_EDITOR_SCREENSHOT"])
            assert browser.save_screenshot(str(shot.with_name(f"{shot.stem}-mix{shot.suffix}")))
        find("save").click()
        wait.until(lambda _: data("saved") == "2")
        assert not find("error").is_displayed()
        # link all: one slider moves every t to its value (not saved)
        find("t-link").click()
        diffuse = find("t-diffuse")
        ActionChains(browser).click_and_hold(diffuse).move_by_offset(
            -diffuse.size["width"] // 5, 0).release().perform()
        settled_after(n)
        linked = {name: float(find(f"t-{name}").get_attribute("value")) for name in MIX_T}
        assert len(set(linked.values())) == 1 and linked["diffuse"] < 0.45, linked
    held = open_stage(stage)
    got = stored_t(get_material(held, LIB_MIX), "ggx")
    assert got["roughness"] == pytest.approx(t_r, abs=1e-6)
    assert got["specular"] == pytest.approx(MIX_T["specular"], abs=1e-6)
