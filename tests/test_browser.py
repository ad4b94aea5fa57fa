"""The playground in a real headless Chromium (Debian's package, driven by Playwright).

The page at ``/`` embeds the 3D view from ``/viser/`` of the same port (viser itself listens
on loopback only); with a token, the view opens after ``/login``.

With ``DRRL_SCREENSHOT_DIR`` set, the scene test also writes ``playground.png`` there (the
README's screenshot: ``DRRL_SCREENSHOT_DIR=docs pytest tests/test_browser.py``).
"""

import os
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.devtools import free_port
from app.devtools.browser import (
    CHROMIUM_ARGS,
    VIEWPORT,
    chromium_path,
    dismiss_notifications,
    open_page,
    save_screenshot,
    scene_colours,
    scene_region,
    wait_for_robots,
)
from app.server import Playground, ServeCfg

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        chromium_path() is None,
        reason="Debian's chromium is not installed at /usr/bin/chromium (apt-get install chromium)",
    ),
]


TOKEN = "browser-test-token"


def test_with_a_token_the_view_opens_after_login():
    """First in the file: its server and browser run before the module's ones start."""
    from playwright.sync_api import sync_playwright

    pg = Playground(ServeCfg(port=free_port(), viser_port=free_port(), token=TOKEN))
    pg.start_in_thread()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium_path(),
                                         args=list(CHROMIUM_ARGS), headless=True)  # fmt: skip
            try:
                page = browser.new_page(viewport=VIEWPORT)
                page.goto(pg.url, timeout=60_000)
                view = page.frame_locator("#view")
                # No cookie yet: the frame holds the login form, not viser's client.
                view.get_by_text("needs its token").wait_for(timeout=30_000)
                assert view.locator("canvas").count() == 0
                assert pg.runner.view_clients == 0
                view.locator("input[name=token]").fill(TOKEN)
                with page.expect_navigation(timeout=30_000):
                    view.get_by_role("button").click()  # the form opens /login at the top
                assert page.url == pg.url  # redirected back, the token left behind
                view.locator("canvas").first.wait_for(state="visible", timeout=60_000)
                wait_for_robots(page)
                cookies = {c["name"]: c for c in page.context.cookies()}
                assert cookies["drrl_view"]["httpOnly"] and TOKEN not in str(cookies)
            finally:
                browser.close()
    finally:
        pg.stop()


@pytest.fixture(scope="module")
def playground():
    pg = Playground(ServeCfg(port=free_port(), viser_port=free_port()))
    pg.start_in_thread()
    yield pg
    pg.stop()


@pytest.fixture(scope="module")
def page(playground):
    with open_page(playground.url) as p:
        yield p


def _api(pg: Playground, method: str, path: str, **kw):
    r = httpx.request(method, f"http://127.0.0.1:{pg.cfg.port}{path}", timeout=10, **kw)
    r.raise_for_status()
    return r.json()


def _wait_for(pred, timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.1)


def test_the_page_shows_both_robots(page, playground):
    assert "drrl playground" in page.title()
    assert page.locator("a[href='/docs']").count() == 1
    # The view comes through the API's port (the proxy), not viser's own.
    assert page.locator("#view").get_attribute("src") == "/viser/"
    # (viser's client adds ?websocket=... to its own URL once connected.)
    assert any(f.url.startswith(playground.url + "viser/") for f in page.frames)
    full = wait_for_robots(page)
    c = scene_colours(full)
    rgb = scene_region(full)
    assert c["reddish"] > 400 and c["bluish"] > 400 and c["distinct"] > 30
    assert rgb.reshape(-1, 3).std(axis=0).mean() > 10  # not a blank canvas
    # The leader stands at +y, right of the follower from the initial camera.
    cols_red = np.nonzero(((rgb[..., 0].astype(int) - rgb[..., 2]) > 60).any(axis=0))[0]
    cols_blue = np.nonzero(((rgb[..., 2].astype(int) - rgb[..., 0]) > 60).any(axis=0))[0]
    assert np.median(cols_red) > np.median(cols_blue)
    out = os.environ.get("DRRL_SCREENSHOT_DIR")
    if out:
        page.wait_for_timeout(4000)  # let the trails grow
        dismiss_notifications(page)
        path = save_screenshot(page, Path(out) / "playground.png")
        assert 10_000 < path.stat().st_size < 500_000


def test_a_delay_chosen_in_the_gui_reaches_the_simulation(page, playground):
    wait_for_robots(page)  # the viewer's loading overlay is gone
    box = page.frame_locator("#view").get_by_label("State delay", exact=True)
    assert box.input_value() == "paper-var"
    # The keyboard, as a user could: open the list, one up from paper-var (the options are
    # paper-low, paper-high, paper-var, ...), Enter. Clicking an option is flaky here: the
    # list's opening transition keeps its items overlapping under a software renderer.
    box.click(timeout=90_000)  # a software renderer on 2 busy cores: slow, not broken
    box.press("ArrowUp")
    box.press("Enter")
    _wait_for(lambda: _api(playground, "GET", "/api/config")["delay"] == "paper-high")
    # paper-high is U(200, 240) ms: once the channel has filled, every sample is that old.
    _wait_for(lambda: _api(playground, "GET", "/api/state")["sample_age_ms"] >= 200)
    ages = []
    for _ in range(5):
        ages.append(_api(playground, "GET", "/api/state")["sample_age_ms"])
        time.sleep(0.1)
    assert all(200 <= a <= 244 for a in ages), ages


def test_an_api_change_shows_in_the_browser_gui(page, playground):
    _api(playground, "PUT", "/api/config", json={"controller": "oracle-ahead"})
    box = page.frame_locator("#view").get_by_label("Controller", exact=True)
    _wait_for(lambda: box.input_value() == "oracle-ahead")


def test_moving_the_target_moves_the_leader(page, playground):
    goal = [0.35, -0.25, 0.25]
    before = np.array(_api(playground, "GET", "/api/state")["leader"]["ee_m"])
    _api(playground, "POST", "/api/target", json={"position": goal})

    def near():
        ee = np.array(_api(playground, "GET", "/api/state")["leader"]["ee_m"])
        return np.linalg.norm(ee - goal) < 0.01

    _wait_for(near, timeout_s=15)
    assert np.linalg.norm(before - goal) > 0.05  # it really moved there
    mode = page.frame_locator("#view").get_by_label("Mode", exact=True)
    _wait_for(lambda: mode.input_value() == "drag")


def test_an_api_plant_change_shows_in_the_browser_gui(page, playground):
    _api(playground, "PUT", "/api/config", json={"plant": "sim2real"})
    box = page.frame_locator("#view").get_by_label("Follower plant", exact=True)
    _wait_for(lambda: box.input_value() == "sim2real", timeout_s=20)
    _api(playground, "PUT", "/api/config", json={"plant": "payload:0.3"})  # not a preset
    _wait_for(lambda: box.input_value() == "custom", timeout_s=20)
    _api(playground, "PUT", "/api/config", json={"plant": "nominal"})


def test_a_fault_button_reaches_the_simulation(page, playground):
    wait_for_robots(page)
    _api(playground, "DELETE", "/api/fault")
    button = page.frame_locator("#view").get_by_role("button", name="Outage 2 s")
    button.click(timeout=90_000)
    # During the 2 s outage nothing gets through and the held sample only ages: watch the
    # age from the click on (a busy machine may answer late, never early).
    oldest = 0.0
    deadline = time.monotonic() + 8.0
    while time.monotonic() < deadline and oldest < 1000:
        oldest = max(oldest, _api(playground, "GET", "/api/state")["sample_age_ms"])
        time.sleep(0.05)
    specs = [f["spec"] for f in _api(playground, "GET", "/api/metrics")["injected_faults"]]
    assert specs == ["outage:0:2"]
    assert oldest >= 1000  # the paper delays alone never hold a sample past 244 ms
    _api(playground, "DELETE", "/api/fault")


def _purple_pixels(page) -> int:
    """Pixels of the compare follower's purple (arm and trail) in the 3D area."""
    from app.devtools.browser import view_pixels

    x = scene_region(view_pixels(page)).astype(int)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    # Purple itself, and purple laid over the blue follower (r above g there, unlike blue).
    return int(np.sum((r > g + 10) & (b > g + 60) & (r > 90)))


def test_ab_compare_from_the_page_reaches_the_simulation_and_shows(page, playground):
    wait_for_robots(page)
    # A moving leader (an earlier test may have parked it): the two followers then differ.
    _api(playground, "PUT", "/api/config", json={"compare": None, "leader_mode": "lissajous"})
    before = _purple_pixels(page)
    select = page.locator("#compare")
    _wait_for(lambda: select.locator("option[value=hold]").count() == 1)
    select.select_option("hold")  # the header's dropdown, as a user would
    _wait_for(lambda: (_api(playground, "GET", "/api/state")["compare"] or {}).get(
        "controller") == "hold")  # fmt: skip
    # The header reads out both errors; the view draws the purple compare arm and trail.
    _wait_for(lambda: "compare (hold)" in page.locator("#status").inner_text(), timeout_s=20)
    _wait_for(lambda: _purple_pixels(page) > before + 300, timeout_s=30)
    # An API change shows in both GUIs (viser's dropdown and the page's).
    _api(playground, "PUT", "/api/config", json={"compare": "oracle"})
    box = page.frame_locator("#view").get_by_label("Compare with", exact=True)
    _wait_for(lambda: box.input_value() == "oracle", timeout_s=20)
    _wait_for(lambda: select.input_value() == "oracle", timeout_s=20)
    assert _api(playground, "GET", "/api/state")["divergences"] == 0
    _api(playground, "PUT", "/api/config", json={"compare": None})
    _wait_for(lambda: select.input_value() == "", timeout_s=20)


def test_record_download_replay_pause_and_scrub_from_the_page(page, playground):
    wait_for_robots(page)
    record = page.locator("#record")
    record.click()  # the header's button reaches the simulation
    _wait_for(lambda: _api(playground, "GET", "/api/state")["recording"] is not None)
    _wait_for(lambda: "Stop recording" in record.inner_text())
    _wait_for(lambda: _api(playground, "GET", "/api/state")["recording"]["t_s"] > 1.5, 20)
    record.click()
    _wait_for(lambda: _api(playground, "GET", "/api/state")["recording"] is None)
    rid = _api(playground, "GET", "/api/recordings")[0]["id"]
    entry = page.locator(f"#recordings .rec[data-id='{rid}']")
    _wait_for(lambda: entry.count() == 1 and entry.locator("button.replay").count() == 1)
    href = entry.locator("a", has_text="csv").get_attribute("href")
    csv_text = httpx.get(f"http://127.0.0.1:{playground.cfg.port}{href}", timeout=10).text
    assert csv_text.startswith("t,x,y,z,") and csv_text.count("\n") > 300
    entry.locator("button.replay").click()  # replay it from the list
    _wait_for(lambda: (_api(playground, "GET", "/api/state")["replay"] or {}).get("id") == rid)
    _wait_for(lambda: page.locator("#replaybar").is_visible())  # the page polls 4 times a s
    page.locator("#replaypause").click()
    _wait_for(lambda: _api(playground, "GET", "/api/state")["replay"]["paused"])
    # Scrub: the range input, moved as a user would, seeks the replay.
    page.locator("#scrub").evaluate(
        "el => { el.value = '0.8'; el.dispatchEvent(new Event('input'));"
        " el.dispatchEvent(new Event('change')); }"
    )
    _wait_for(lambda: _api(playground, "GET", "/api/state")["replay"]["step"] == 200)
    rp = _api(playground, "GET", "/api/state")["replay"]
    assert rp["max_deviation_rad"] == 0.0 and rp["desync"] == ""
    _wait_for(lambda: page.locator("#replaytime").inner_text().startswith("0.80"))
    # An API change shows in the page: the replay stopped, a recording started.
    _api(playground, "POST", "/api/pause", json={"paused": False})
    _api(playground, "POST", "/api/replay", json={"id": None})
    _wait_for(lambda: not page.locator("#replaybar").is_visible())
    _api(playground, "POST", "/api/record", json={"on": True})
    _wait_for(lambda: "Stop recording" in record.inner_text())
    _api(playground, "POST", "/api/record", json={"on": False})
    _wait_for(lambda: "Stop recording" not in record.inner_text())


def _orange_pixels(page) -> int:
    """Pixels of the translucent orange sample arm (orange over the floor or the leader)."""
    from app.devtools.browser import view_pixels

    x = scene_region(view_pixels(page)).astype(int)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    return int(np.sum((r > b + 50) & (g > b + 25)))


def test_belief_arms_from_the_gui_reach_the_view_and_api_changes_show(page, playground):
    wait_for_robots(page)
    _api(playground, "PUT", "/api/view", json={"sample_arm": False, "estimate_arm": False,
                                               "rollout": False})  # fmt: skip
    page.wait_for_timeout(1000)
    before = _orange_pixels(page)
    view = page.frame_locator("#view")
    box = view.get_by_label("Arm at its sample", exact=True)
    box.check(timeout=90_000)  # the GUI's checkbox reaches the simulation process
    _wait_for(lambda: _api(playground, "GET", "/api/view")["sample_arm"])
    _wait_for(lambda: _orange_pixels(page) > before + 300, timeout_s=30)  # the arm is drawn
    # An API change shows in the GUI; the rollout comes with a polyline of the estimate.
    _api(playground, "PUT", "/api/view", json={"estimate_arm": True, "rollout": True})
    est = view.get_by_label("Arm at its estimate", exact=True)
    _wait_for(lambda: est.is_checked(), timeout_s=20)
    _wait_for(lambda: view.get_by_label("Estimator's rollout", exact=True).is_checked())
    b = _api(playground, "GET", "/api/belief")
    assert b["rollout_ee_m"] and len(b["rollout_ee_m"]) >= 2 and b["estimate_q"]
    rtf = _api(playground, "GET", "/api/metrics")["realtime_factor"]
    assert rtf > 0.5, rtf  # a sanity floor under test load; drrl bench --serve measures it
    _api(playground, "PUT", "/api/view", json={"sample_arm": False, "estimate_arm": False,
                                               "rollout": False})  # fmt: skip
    _wait_for(lambda: not box.is_checked(), timeout_s=20)


def test_a_lesson_from_the_gui_sets_its_scene(page, playground):
    from app.lessons import lesson

    wait_for_robots(page)
    frame = page.frame_locator("#view")
    frame.get_by_text("Lessons", exact=True).click(timeout=60_000)
    les = lesson("variance")  # the third of the list
    box = frame.get_by_label("Lesson", exact=True)
    box.click(timeout=60_000)  # the keyboard, as in the delay test: clicks on items are flaky
    box.press("ArrowDown")
    box.press("ArrowDown")
    box.press("Enter")
    _wait_for(lambda: box.input_value() == les.title, timeout_s=20)
    _wait_for(lambda: frame.get_by_text(les.caption[0][:40]).count() > 0, timeout_s=20)
    frame.get_by_role("button", name="Show B").click(timeout=30_000)
    _wait_for(lambda: _api(playground, "GET", "/api/config")["delay"] == "paper-var",
              timeout_s=20)  # fmt: skip
    frame.get_by_role("button", name="Show A").click(timeout=30_000)
    _wait_for(lambda: _api(playground, "GET", "/api/config")["delay"] == "uniform:130:150",
              timeout_s=20)  # fmt: skip
    assert _api(playground, "GET", "/api/config")["controller"] == "extrapolate"
    _api(playground, "PUT", "/api/config", json={"delay": "paper-var"})
