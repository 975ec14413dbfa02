"""The operator page in a real browser: Debian's Chromium, headless, driven by Playwright
(its driver only; the browser is the system's, installed by .ci/run, never downloaded)."""

from __future__ import annotations

import os
import shutil
import time
from urllib.parse import urlsplit

import cv2
import numpy as np
import pytest

from appliance.service.keys import KeyFile
from tests.conftest import small_rig_config
from tests.service_process import running_daemon
from tests.test_preview import ENTER_DRIFT_SETTLE, SMALL_RIG_PLACEMENT

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
KIOSK_SIZES = [(1280, 800), (800, 480)]


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing: .ci/run installs Debian's package")
        pytest.skip("no chromium on this machine (CI installs it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox"])
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def kiosk(tmp_path_factory, browser):
    """The daemon with an operator key and a finger that enters, drifts and settles; a page on it."""
    folder = tmp_path_factory.mktemp("kiosk")
    extra = {"simulator": {"motion": {"keyframes": ENTER_DRIFT_SETTLE}},
             "placement": {**SMALL_RIG_PLACEMENT, "auto_capture_hold_s": 0.6}, "preview": {"idle_s": 1.0}}
    config_path = small_rig_config(folder, extra)
    key, _ = KeyFile(folder / "api-keys.json").add("kiosk", "operator")
    with running_daemon(config_path) as daemon:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.console_errors, page.foreign = [], []
        page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
        page.on("pageerror", lambda e: page.console_errors.append(str(e)))
        host = urlsplit(daemon.base).netloc
        page.on("request", lambda r: urlsplit(r.url).netloc != host and page.foreign.append(r.url))
        page.key, page.base, page.screens = key, daemon.base, folder
        yield page
        page.close()


def wait_until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_the_page_loads_from_this_host_alone_and_asks_for_a_key(kiosk):
    kiosk.goto(kiosk.base + "/")
    kiosk.wait_for_selector("#login[open]")
    assert kiosk.is_visible("#key")
    assert kiosk.console_errors == [] and kiosk.foreign == []
    # Before any result the tiles are empty, not broken images showing their alt text.
    assert kiosk.evaluate("[...document.querySelectorAll('figure img:not([src])')]"
                          ".every((img) => getComputedStyle(img).color === 'rgba(0, 0, 0, 0)')")


def test_a_wrong_key_is_refused(kiosk):
    kiosk.fill("#key", kiosk.key + "x")
    kiosk.press("#key", "Enter")
    wait_until(lambda: "not valid" in kiosk.inner_text("#login-error"), 10, "the refusal")
    assert kiosk.is_visible("#login[open]")
    # The browser logs the 401 itself; that is the refusal, not an error of the page.
    assert all("401" in e for e in kiosk.console_errors), kiosk.console_errors
    kiosk.console_errors.clear()


def test_after_login_the_preview_updates_guidance_follows_the_finger_and_auto_capture_fires(kiosk):
    kiosk.fill("#key", kiosk.key)
    kiosk.press("#key", "Enter")
    kiosk.wait_for_selector("#login", state="hidden")
    first = int(wait_until(lambda: kiosk.get_attribute("#frame-number", "data-frame"), 20, "a preview frame"))
    codes: list[str] = []

    def settled_and_captured() -> bool:
        code = kiosk.get_attribute("#guidance", "data-code")
        if code and (not codes or codes[-1] != code):
            codes.append(code)
        return bool(kiosk.get_attribute("#result-id", "data-id")) and kiosk.inner_text("#stage") == "Done"

    wait_until(settled_and_captured, 40, "guidance to settle and the auto-capture's result")
    assert int(kiosk.get_attribute("#frame-number", "data-frame")) > first + 10  # the preview kept updating
    assert kiosk.evaluate("document.getElementById('preview').naturalWidth") > 0
    order = [codes.index(code) for code in ("no_finger", "move_left", "farther", "ready")]
    assert order == sorted(order), codes
    # The list of recent captures is fetched once the job has ended, a moment after "Done".
    wait_until(lambda: "auto-capture" in kiosk.inner_text("#recent"), 10, "the capture in the recent list")
    wait_until(lambda: kiosk.evaluate("['albedo', 'normals', 'print'].every((id) => "
                                      "document.getElementById(id).naturalWidth > 0)"), 15, "the result images")
    wait_until(lambda: kiosk.get_attribute("#shaded", "data-shaded"), 15, "the shaded depth")


def test_a_capture_from_the_keyboard_runs_to_a_result_on_the_page(kiosk):
    before = kiosk.get_attribute("#result-id", "data-id")
    kiosk.keyboard.press("c")
    stages: list[str] = []

    def new_result() -> bool:
        stages.append(kiosk.inner_text("#stage"))
        return kiosk.get_attribute("#result-id", "data-id") not in (None, before) and stages[-1] == "Done"

    wait_until(new_result, 40, "the capture's result")
    assert any(s.startswith(("Queued", "Capturing frame", "Reconstructing", "Storing")) for s in stages), stages
    assert kiosk.inner_text("#verdict") == "" or kiosk.inner_text("#verdict").startswith("Verdict")


@pytest.mark.parametrize("size", KIOSK_SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_screenshots_at_kiosk_sizes_are_not_blank(kiosk, size):
    kiosk.set_viewport_size({"width": size[0], "height": size[1]})
    time.sleep(0.3)
    path = kiosk.screens / f"kiosk-{size[0]}x{size[1]}.png"
    kiosk.screenshot(path=str(path))
    image = cv2.imread(str(path))
    assert image.shape[:2] == (size[1], size[0])
    assert image.std() > 20 and len(np.unique(image.reshape(-1, 3), axis=0)) > 200
    # Everything needed is on one screen: the capture button and the guidance are in view.
    for selector in ("#capture", "#guidance", "#progress"):
        box = kiosk.locator(selector).bounding_box()
        assert box and box["y"] + box["height"] <= size[1] and box["x"] + box["width"] <= size[0], selector


def test_the_api_docs_render_every_route_from_this_host(kiosk):
    # Swagger UI 4 (swagger-ui-bundle) could not read FastAPI's OpenAPI 3.1: "Unable to
    # render this definition", while curl saw a 200.
    kiosk.goto(kiosk.base + "/docs")
    kiosk.wait_for_selector(".opblock", timeout=20_000)
    paths = len(kiosk.evaluate("fetch('/openapi.json').then((r) => r.json()).then((d) => Object.keys(d.paths))"))
    assert kiosk.locator(".opblock-tag-section").count() > 0
    assert "Unable to render" not in kiosk.inner_text("body")
    assert kiosk.locator(".opblock").count() >= paths > 20
    assert kiosk.console_errors == [] and kiosk.foreign == []
    kiosk.goto(kiosk.base + "/")
    kiosk.wait_for_selector("#login", state="hidden")


def test_logout_returns_to_the_login_and_nothing_went_wrong(kiosk):
    kiosk.set_viewport_size({"width": 1280, "height": 800})
    kiosk.click("#logout")
    kiosk.wait_for_selector("#login[open]")
    assert kiosk.evaluate("fetch('/v1/status').then((r) => r.status)") == 401
    kiosk.console_errors[:] = [e for e in kiosk.console_errors if "401" not in e]  # the probe just above
    assert kiosk.console_errors == [] and kiosk.foreign == []
