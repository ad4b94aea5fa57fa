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
    CAP_WARM_S,
    CHROMIUM_ARGS,
    VIEWPORT,
    cap_fps,
    chromium_path,
    dismiss_notifications,
    gl_contexts_lost,
    open_page,
    page_frames,
    save_screenshot,
    scene_colours,
    scene_region,
    uncapped,
    view_frame,
    wait_for_robots,
)
from app.sim import lessons
from app.view.controls import FAULT_BUTTONS
from app.view.gui import TORQUE_TABLES
from app.web.server import Playground, ServeCfg
from drrl_core.controllers.residual import shipped_policy
from drrl_core.operator import clamp_target, workspace_violation

pytestmark = [
    pytest.mark.browser,
    pytest.mark.xdist_group("browser"),  # one worker: the module's server and page are shared
    pytest.mark.skipif(
        chromium_path() is None,
        reason="Debian's chromium is not installed at /usr/bin/chromium (apt-get install chromium)",
    ),
]


TOKEN = "browser-test-token"
MAX_FPS = 1
"""The module's page paints at most this often (:data:`app.devtools.browser.FPS_CAP_JS`).
Chromium's software renderer otherwise paints as often as a core allows (about 2.5 frames a
second on the 2-core machine, 1.1 cores), and the page's scripts, the server and the tests
wait behind it: the browser tests took 645 s uncapped, 320 s capped. A test of how soon the
page applies the server's messages lifts the cap (``page_at_its_own_rate``); the view at a
browser's own rate is ``drrl bench --serve``'s measurement."""


def test_with_a_token_the_view_opens_after_login():
    """First in the file: its server and browser run before the module's ones start. Then,
    on the same server, a spectator's page, and the server's restart seen from the page."""
    from playwright.sync_api import sync_playwright

    pg = Playground(ServeCfg(port=free_port(), viser_port=free_port(), token=TOKEN))
    pg.start_in_thread()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium_path(),
                                         args=list(CHROMIUM_ARGS), headless=True)  # fmt: skip
            try:
                page = browser.new_page(viewport=VIEWPORT)
                cap_fps(page, MAX_FPS)  # (as the module's page: the suite's time)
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
                _a_spectator_watches_without_the_token_and_changes_nothing(browser, pg)
                pg = _a_restarted_server_comes_back_in_the_view_by_itself(page, pg)
            finally:
                browser.close()
    finally:
        pg.stop()


def _a_restarted_server_comes_back_in_the_view_by_itself(page, pg: Playground) -> Playground:
    """The server stopped and started again on its ports (here on another controller), the
    page left alone: the view says it reconnects while the server is gone, then loads again
    by itself and shows the new server's controls; no click anywhere. Returns the new one."""
    from app.sim.config import LiveCfg

    cfg = pg.cfg
    pg.stop()
    note = page.locator("#viewnote")
    note.wait_for(state="visible", timeout=30_000)
    assert "reconnecting" in note.inner_text()
    new = Playground(ServeCfg(port=cfg.port, viser_port=cfg.viser_port, token=TOKEN),
                     LiveCfg(controller="hold"))  # fmt: skip
    new.start_in_thread()
    try:
        note.wait_for(state="hidden", timeout=90_000)
        wait_for_robots(page)
        _tab(page, "Agent")
        box = _view(page).get_by_label("Controller", exact=True)
        _wait_for(lambda: box.input_value() == "hold", timeout_s=60)
    except BaseException:
        new.stop()
        raise
    return new


def _a_spectator_watches_without_the_token_and_changes_nothing(browser, pg: Playground):
    """The watch link (``/?watch``) in a browser of its own (no cookie, no token): the view
    shows the robots; a person types into a box, ticks a checkbox and drags across the view,
    and the simulation never changes; the page's own calls are refused by name; what the
    driving side changes shows on it."""
    bearer = {"Authorization": f"Bearer {TOKEN}"}
    context = browser.new_context(viewport=VIEWPORT)  # no cookie of the driving page
    cap_fps(context, MAX_FPS)
    try:
        watcher = context.new_page()
        watcher.goto(pg.url + "?watch", timeout=60_000)
        wait_for_robots(watcher)  # the view, without the login form
        assert "Watching" in watcher.locator("#hint").inner_text()
        assert watcher.locator("#record").is_disabled()
        assert watcher.locator("#compare").is_disabled()
        frame = _view(watcher)
        before = _api(pg, "GET", "/api/config")
        _tab(watcher, "Network")
        loss = _number_box(frame, "Packet loss")
        _wait_for(loss.is_disabled, timeout_s=20)
        _type_into(watcher, loss.element_handle(timeout=60_000), "0.5")
        _tab(watcher, "Run")
        paused = frame.get_by_label("Paused", exact=True)
        _wait_for(paused.is_disabled, timeout_s=20)  # the page disables a tab's boxes as it mounts
        paused.click(force=True, timeout=60_000)
        box = watcher.locator("#view").bounding_box()
        watcher.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
        watcher.mouse.down()
        watcher.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.4, steps=8)
        watcher.mouse.up()
        time.sleep(2.0)  # what a change takes to arrive from a driving page, with room
        assert _api(pg, "GET", "/api/config") == before
        said = watcher.evaluate(
            "() => api('POST', '/api/record', {on: true}).then(() => 'taken', e => e.message)"
        )
        assert "spectator" in said and "/?watch" in said
        assert "spectator" in watcher.locator("#refused").inner_text()
        # The driving side's change shows in the watching page's header.
        _api(pg, "PUT", "/api/config", json={"controller": "hold"}, headers=bearer)
        _wait_for(lambda: "| hold |" in watcher.locator("#status").inner_text(), timeout_s=30)
    finally:
        context.close()


@pytest.fixture(scope="module")
def playground():
    pg = Playground(ServeCfg(port=free_port(), viser_port=free_port()))
    pg.start_in_thread()
    yield pg
    pg.stop()


@pytest.fixture
def page_at_its_own_rate(page):
    """The module's page painting at its own rate within the test (:data:`MAX_FPS` lifted):
    for what depends on how soon the page's own frames apply the server's messages."""
    with uncapped(page):
        yield page


_CONSOLE: list[str] = []
"""The page's console and errors (the iframe's too), quoted when a wait fails."""
_DIAG: list = []
"""The module's playground and page, whose counters a failed wait reports."""


@pytest.fixture(scope="module")
def page(playground):
    _DIAG[:] = [playground]
    with open_page(playground.url, max_fps=MAX_FPS) as p:
        p.on("console", lambda m: _CONSOLE.append(f"{m.type}: {m.text}"[:300]))
        p.on("pageerror", lambda e: _CONSOLE.append(f"pageerror: {e}"[:300]))
        p.on("crash", lambda _: _CONSOLE.append("page crashed"))
        _DIAG.append(p)
        yield p


@pytest.fixture(autouse=True)
def _view_renders(request):
    """Each test starts on a page whose WebGL context is alive: software WebGL may lose it
    (its GPU process restarted) and the view then applies no update until a reload. A loss
    is said in the test's output; what the tests check stays the same."""
    if "page" not in request.fixturenames:
        yield
        return
    p = request.getfixturevalue("page")
    if gl_contexts_lost(p):
        print(f"WebGL context lost before {request.node.name}: page reloaded")
        p.reload(timeout=60_000)
        p.frame_locator("#view").locator("canvas").first.wait_for(state="visible",
                                                                  timeout=60_000)  # fmt: skip
    yield


def _diagnosis() -> str:
    """What the server and the page said, for a wait that timed out (a stalled view tells
    its clients, frames and the page's last console lines apart)."""
    out = []
    if _DIAG:
        pg = _DIAG[0]
        try:
            out.append(f"view_clients={pg.runner.view_clients} view_frames={pg.runner.view_frames}"
                       f" view_hz={pg.runner.view_hz:.1f} view_lag_s={pg.runner.view_lag_s:.2f}"
                       f" rtf={pg.runner.realtime_factor:.2f}")  # fmt: skip
        except Exception as e:  # the diagnosis must not hide the failure
            out.append(f"no server counters: {e}")
    if len(_DIAG) > 1:
        out.append(_gl_lost_text(_DIAG[1]))
    return "; ".join(out + ["console: " + " | ".join(_CONSOLE[-12:])])


def _gl_lost_text(p) -> str:
    try:
        return f"webgl contexts lost={gl_contexts_lost(p)}"
    except Exception as e:
        return f"webgl state unknown: {e}"


def _api(pg: Playground, method: str, path: str, **kw):
    r = httpx.request(method, f"http://127.0.0.1:{pg.cfg.port}{path}", timeout=10, **kw)
    r.raise_for_status()
    return r.json()


def _wait_for(pred, timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"condition not reached in time ({_diagnosis()})"
        time.sleep(0.1)


def _view(page):
    """The 3D view's frame, loaded (:func:`app.devtools.browser.view_frame`; its locators
    save 2 of the 6 s a click takes on a busy renderer)."""
    frame = view_frame(page)
    assert frame is not None, "the page holds no 3D view"
    return frame


_TAB_JS = """(name) => {
    const tab = [...document.querySelectorAll('[role=tab]')].find(
        e => e.textContent.trim() === name && e.getClientRects().length > 0);
    if (!tab) return null;
    if (tab.getAttribute('aria-selected') === 'true') return true;
    tab.focus();
    return false;
}"""
"""Whether the tab named is open (null: not drawn yet); focuses it when it is not."""


def _tab(page, name: str) -> None:
    """Open a tab of the controls (Agent, Network, Leader, View, Run, Lessons) or of the
    charts panel (Tracking, A/B, Torques, Delay)."""

    # The keyboard, as a user could (focus and Enter): tabs are how a test gets to the
    # control it means, and Playwright's click (actionability, scroll, mouse events) takes
    # 4-7 s a tab on a software renderer against about 1 s. Controls get real clicks.
    def opened() -> bool:
        state = _view(page).evaluate(_TAB_JS, name)
        if state is False:
            page.keyboard.press("Enter")
        return state is True

    _wait_for(opened, timeout_s=90)


def _charts(page) -> dict:
    """The uPlot charts drawn now, by title: their series' labels and data (viser's client
    registers every chart it draws under ``window.__viserTestpoints``)."""
    return _view(page).evaluate(
        """() => Object.fromEntries(Object.values(window.__viserTestpoints?.uplots ?? {})
            .filter(u => u.chart.root.isConnected && u.chart.width > 0)
            .map(u => [u.chart.root.querySelector('.u-title')?.textContent ?? '',
                       {labels: u.chart.series.map(s => s.label),
                        x_range: [u.chart.scales.x.min, u.chart.scales.x.max],
                        data: u.chart.data.map(a => Array.from(a, v => Number.isFinite(v)
                                                                  ? v : null))}]))"""
    )


def test_the_test_page_paints_at_most_its_cap_and_uncapped_at_its_own_rate(page):
    """The module's page is capped at :data:`MAX_FPS` (the suite's time depends on it), and
    ``uncapped`` lifts the cap."""
    wait_for_robots(page)
    # (a page paints at its own rate for its first seconds: CAP_WARM_S)
    _wait_for(lambda: view_frame(page).evaluate("() => performance.now()") > 1000 * CAP_WARM_S,
              timeout_s=2 * CAP_WARM_S)  # fmt: skip

    def fps(span_s: float = 4.0) -> float:
        f0, t0 = page_frames(page), time.monotonic()
        time.sleep(span_s)
        return (page_frames(page) - f0) / (time.monotonic() - t0)

    capped = fps()
    assert 0 < capped <= MAX_FPS + 0.5, capped
    with uncapped(page):
        own = fps()
    assert own > capped, (own, capped)


def test_the_page_shows_both_robots(page, playground):
    assert "drrl playground" in page.title()
    assert page.locator("a[href='/docs']").count() == 1
    # The view comes through the API's port (the proxy), not viser's own.
    # Chromium here renders WebGL in software (SwiftShader): the view at half the pixel ratio.
    assert page.locator("#view").get_attribute("src") == "/viser/?fixedDpr=0.5"
    other = page.context.browser.new_page(viewport=VIEWPORT)
    try:
        other.goto(playground.url + "?view_dpr=1", timeout=60_000)  # the ratio asked for
        assert other.locator("#view").get_attribute("src") == "/viser/?fixedDpr=1"
        other.goto(playground.url + "?view_dpr=abc", timeout=60_000)  # refused, said so
        assert other.locator("#view").get_attribute("src") == "/viser/?fixedDpr=0.5"
        assert "view_dpr must be a number" in other.locator("#refused").inner_text()
    finally:
        other.close()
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
    # Software WebGL (this suite's SwiftShader): viser's toast over the scene is hidden.
    visible_toasts_js = """() => [...document.querySelectorAll('.mantine-Notification-root')]
        .filter(e => e.checkVisibility()).map(e => e.textContent)"""
    _wait_for(lambda: not any("software WebGL" in t for t in _view(page).evaluate(
        visible_toasts_js)), timeout_s=30)  # fmt: skip
    out = os.environ.get("DRRL_SCREENSHOT_DIR")
    if out:
        page.wait_for_timeout(4000)  # let the trails grow
        dismiss_notifications(page)
        path = save_screenshot(page, Path(out) / "playground.png")
        assert 10_000 < path.stat().st_size < 500_000


def test_dragging_the_gizmo_with_the_mouse_moves_the_target_and_never_resets(
    page_at_its_own_rate, playground
):
    """An arrow and a 400 px pull out of the workspace, with the real mouse on the 3D
    canvas: the target moves (along the arrow, then clamped to
    where the leader can go), grabbing it switches the autopilot to drag, the leader follows,
    and no follower resets in the next 10 s (a long pull put the target behind the base and
    the follower reset twice a second); the gizmo stays drawn. The hint says what to drag."""
    # (at the page's own rate throughout: capped, the pull aimed at a gizmo drawn where it
    # was seconds ago)
    page = page_at_its_own_rate
    # Early in the module: the view still has its initial camera, side by side (the
    # projection below assumes both; a reload to restore them cost 12 s).
    wait_for_robots(page)
    dismiss_notifications(page)
    assert "Drag the coloured arrows" in page.locator("#hint").inner_text()
    _api(playground, "PUT", "/api/config", json={"leader_mode": "lissajous", "compare": None})
    # Paused while the mouse finds and pulls the handles: the gizmo holds still and the two
    # cores draw the view instead of stepping the loop.
    _api(playground, "POST", "/api/pause", json={"paused": True})
    try:
        page.wait_for_timeout(1500)
        h = _gizmo_handles(page, playground)
        before = np.array(_api(playground, "GET", "/api/state")["target_m"])
        _drag(page, h["x"]["middle"], 60 * h["x"]["dir"])
        _wait_for(lambda: _api(playground, "GET", "/api/config")["leader_mode"] == "drag", 30)
        _wait_for(lambda: np.linalg.norm(np.array(_api(playground, "GET", "/api/state")[
            "target_m"]) - before) > 0.03, 30)  # fmt: skip
        after = np.array(_api(playground, "GET", "/api/state")["target_m"])
        # Along the arrow, then clamped into the workspace (where the pull left it, so the
        # clamp of some pull along x is where the target is).
        pulls = [clamp_target(before + [dx, 0.0, 0.0]) for dx in np.linspace(0.0, 0.4, 401)]
        miss = min(np.linalg.norm(after - q) for q in pulls)
        assert after[0] - before[0] > 0.05 and miss < 0.01, (before, after, miss)
        # The long pull: the x arrow 400 px back, behind the base.
        page.wait_for_timeout(1500)
        h = _gizmo_handles(page, playground)
        resets = _api(playground, "GET", "/api/state")["divergences"]
        before = np.array(_api(playground, "GET", "/api/state")["target_m"])
        _drag(page, h["x"]["middle"], -400 * h["x"]["dir"], steps=20)
        page.wait_for_timeout(1000)
    finally:
        _api(playground, "POST", "/api/pause", json={"paused": False})
    target = np.array(_api(playground, "GET", "/api/state")["target_m"])
    # Pulled back toward (and past) the base: held on the workspace's boundary, not refused.
    assert target[0] < before[0] - 0.15 and workspace_violation(target) == "", (target, before)
    assert workspace_violation(target, 5e-3) != "", target
    time.sleep(10.0)
    s = _api(playground, "GET", "/api/state")
    assert s["divergences"] == resets, s.get("last_divergence")
    assert np.linalg.norm(np.array(s["leader"]["ee_m"]) - target) < 0.02
    _gizmo_handles(page, playground)  # still drawn where the target is
    _api(playground, "PUT", "/api/config", json={"leader_mode": "lissajous"})  # as it was


def test_a_delay_chosen_in_the_gui_reaches_the_simulation(page, playground):
    wait_for_robots(page)  # the viewer's loading overlay is gone
    _tab(page, "Network")
    box = _view(page).get_by_label("State delay", exact=True)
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
    _tab(page, "Agent")
    box = _view(page).get_by_label("Controller", exact=True)
    _wait_for(lambda: box.input_value() == "oracle-ahead")
    # The readout's first line names the controller it measures.
    _tab(page, "Tracking")
    _wait_for(lambda: " · oracle-ahead · " in page.evaluate(READOUT_JS), timeout_s=30)


def test_moving_the_target_moves_the_leader(page, playground):
    goal = [0.35, -0.25, 0.25]
    before = np.array(_api(playground, "GET", "/api/state")["leader"]["ee_m"])
    _api(playground, "POST", "/api/target", json={"position": goal})

    def near():
        ee = np.array(_api(playground, "GET", "/api/state")["leader"]["ee_m"])
        return np.linalg.norm(ee - goal) < 0.01

    _wait_for(near, timeout_s=15)
    assert np.linalg.norm(before - goal) > 0.05  # it really moved there
    _tab(page, "Leader")
    mode = _view(page).get_by_label("Mode", exact=True)
    _wait_for(lambda: mode.input_value() == "drag")


def test_an_api_plant_change_shows_in_the_browser_gui(page, playground):
    _api(playground, "PUT", "/api/config", json={"plant": "sim2real"})
    _tab(page, "Agent")
    box = _view(page).get_by_label("Follower plant", exact=True)
    _wait_for(lambda: box.input_value() == "sim2real", timeout_s=20)
    _api(playground, "PUT", "/api/config", json={"plant": "payload:0.3"})  # not a preset
    _wait_for(lambda: box.input_value() == "custom", timeout_s=20)
    _api(playground, "PUT", "/api/config", json={"plant": "nominal"})
    _wait_for(lambda: box.input_value() == "nominal", timeout_s=20)
    # The GUI's choice reaches the simulation: one down from nominal is sim2real.
    box.click(timeout=90_000)
    box.press("ArrowDown")
    box.press("Enter")
    _wait_for(lambda: _api(playground, "GET", "/api/config")["plant"] == "sim2real", 20)
    _api(playground, "PUT", "/api/config", json={"plant": "nominal"})


HEADER_AND_READOUT_JS = """() => {
  const view = document.getElementById('view').contentDocument;
  const readout = Array.from(view.querySelectorAll('p'))
    .map(e => e.textContent).find(t => /^t [0-9.]+ s /.test(t));
  return [document.getElementById('status').textContent, readout ?? ''];
}"""


def test_the_header_keeps_up_with_the_views_readout(page_at_its_own_rate, playground):
    """The header's time against the readout's, read in one go: within 0.5 s (it ran 1.3 s
    behind, up to 2.7 s, while each poll waited behind a software-rendered frame)."""
    import re

    page = page_at_its_own_rate
    wait_for_robots(page)
    behind = []
    for _ in range(40):
        header, readout = page.evaluate(HEADER_AND_READOUT_JS)
        h, r = re.search(r"^t ([0-9.]+) s", header), re.search(r"^t ([0-9.]+) s", readout)
        if h and r:
            behind.append(float(r.group(1)) - float(h.group(1)))
        time.sleep(0.25)
    assert len(behind) >= 30, (len(behind), header, readout)
    behind.sort()
    assert abs(behind[len(behind) // 2]) <= 0.5, behind  # the median
    # Nine readings in ten within 1 s either way (with another process on one core, one
    # reading of 40 had the view's readout 1.2 s behind the header: the view's lag, not the
    # header's).
    n = len(behind)
    assert max(abs(behind[int(0.1 * n)]), abs(behind[int(0.9 * n)])) <= 1.0, behind


READOUT_JS = """() => {
  const view = document.getElementById('view').contentDocument;
  return Array.from(view.querySelectorAll('p'))
    .map(e => e.textContent).find(t => /^t [0-9.]+ s /.test(t)) ?? '';
}"""


def test_a_slow_browser_holds_the_view_back_instead_of_falling_behind(page, playground):
    """A second page whose CPU is throttled 25x paints far slower than the view sends. The
    view waits for it (app.view.lag): its readout stays within a few of its own frames of the
    server (a frame every few seconds). Without the wait the queue only grew: 5, 34 then
    118 s behind within 45 s, three readings (36 s in CI, where the loop kept real time
    and so the view its full rate)."""
    import re

    from app.view.pacer import VIEW_HZ

    other = page.context.browser.new_page(viewport=VIEWPORT)
    try:
        other.goto(playground.url, timeout=60_000)
        wait_for_robots(other)
        cdp = other.context.new_cdp_session(other)
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": 25})
        behind, rates = [], []
        # 30 s, longer (up to 75) until six readings: each one takes seconds on the throttled
        # page, 11 s on a slow day with the other core busy (four in 45 s, all held: 11-17 s).
        # Unheld, the queue read 5 then 34 s behind within the first 30 s.
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < 30 or (len(behind) < 6 and t < 75):
            readout = other.evaluate(READOUT_JS)  # slow itself on a throttled page
            t_server = _api(playground, "GET", "/api/state")["t"]
            m = re.search(r"^t ([0-9.]+) s", readout)
            if m:
                behind.append(t_server - float(m.group(1)))
            rates.append(playground.runner.view_hz)
            time.sleep(0.5)
        # Its second half: a queue that grows reads 34 and 118 s there (and, each reading
        # slower than the last, fewer than three of them); held, 4-9 s here on an idle
        # machine, 6-16 s with another process on one core.
        last = sorted(behind[len(behind) // 2 :])
        assert len(last) >= 3, behind
        assert last[len(last) // 2] <= 20.0, behind  # the median
        assert min(rates) < VIEW_HZ, rates  # the view slowed down for it
    finally:
        other.close()
    # The throttled page gone, nothing holds the view back: its lag falls back.
    _wait_for(lambda: playground.runner.view_lag_s < 1.0, timeout_s=30)


HEADER_BOXES_JS = """() => {
  const box = e => { const r = e.getBoundingClientRect();
                     return [r.left, r.top, r.right, r.bottom]; };
  const others = document.querySelectorAll('header h1, header a, #results');
  const status = document.getElementById('status');
  return {status: box(status), text: status.textContent, others: [...others].map(box),
          width: innerWidth};
}"""


def test_a_long_header_status_keeps_clear_of_the_title_and_links(page, playground):
    """With a compare follower that resets (the longest status), at 1280 and 1024 px wide:
    the status overlaps neither the title nor a link and stays inside the window (floated
    beside them, it ran into the links line)."""
    wait_for_robots(page)
    _api(playground, "PUT", "/api/config", json={"compare": "pd"})
    try:
        _wait_for(lambda: "resets" in page.evaluate(HEADER_BOXES_JS)["text"], 60)
        for w in (1280, 1024):
            page.set_viewport_size({"width": w, "height": 800})
            page.wait_for_timeout(1000)
            out = page.evaluate(HEADER_BOXES_JS)
            x0, y0, x1, y1 = out["status"]
            assert 0 <= x0 and x1 <= w + 1, (w, out)
            for a0, b0, a1, b1 in out["others"]:
                apart = x1 <= a0 or a1 <= x0 or y1 <= b0 or b1 <= y0
                assert apart, (w, out)
    finally:
        page.set_viewport_size(VIEWPORT)
        _api(playground, "PUT", "/api/config", json={"compare": None})


def test_a_fault_button_reaches_the_simulation(page, playground):
    wait_for_robots(page)
    _api(playground, "DELETE", "/api/fault")
    _tab(page, "Run")
    _tab(page, "Tracking")
    button = _view(page).get_by_role("button", name="Outage 2 s")
    button.click(timeout=90_000)

    def specs() -> list[str]:
        return [f["spec"] for f in _api(playground, "GET", "/api/metrics")["injected_faults"]]

    # The click travels through viser's socket to the simulation process: on a busy machine
    # it lands seconds later (CI once took more than 8 s), so the watch starts when it has.
    _wait_for(lambda: specs() == ["outage:0:2"], timeout_s=60)
    # During the 2 s outage nothing gets through and the held sample only ages.
    oldest = 0.0
    deadline = time.monotonic() + 8.0
    while time.monotonic() < deadline and oldest < 1000:
        oldest = max(oldest, _api(playground, "GET", "/api/state")["sample_age_ms"])
        time.sleep(0.05)
    assert specs() == ["outage:0:2"]
    assert oldest >= 1000  # the paper delays alone never hold a sample past 244 ms

    def marked(title: str) -> int:  # points of the chart's fault band above zero
        c = _charts(page).get(title)
        return 0 if c is None else sum(1 for v in c["data"][c["labels"].index("fault")] if v)

    # The outage is shaded on both charts: about 2 s of the 10 s window (100 of 500 points).
    _wait_for(lambda: marked("Tracking error") >= 60 and marked("Age of the agent's sample")
              >= 60, timeout_s=20)  # fmt: skip
    _api(playground, "DELETE", "/api/fault")
    # An API fault shows too: a spike acts until cleared, so the band grows from now on.
    _wait_for(lambda: marked("Tracking error") == 0, timeout_s=30)
    _api(playground, "POST", "/api/fault", json={"spec": "spike:0.05:300"})
    _wait_for(lambda: marked("Tracking error") >= 10, timeout_s=20)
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
    _tab(page, "Agent")
    box = _view(page).get_by_label("Compare with", exact=True)
    _wait_for(lambda: box.input_value() == "oracle", timeout_s=20)
    _wait_for(lambda: select.input_value() == "oracle", timeout_s=20)
    assert _api(playground, "GET", "/api/state")["divergences"] == 0
    _api(playground, "PUT", "/api/config", json={"compare": None})
    _wait_for(lambda: select.input_value() == "", timeout_s=20)


def test_time_charts_keep_their_data_in_view_across_tab_switches(page, playground):
    """Tracking -> A/B -> Tracking (and Delay -> Tracking): each time chart's x range covers
    its data's last seconds, not a window kept from when it was last shown; the A/B chart
    drops its lines once compare is off."""
    wait_for_robots(page)
    _api(playground, "PUT", "/api/config", json={"compare": "hold", "leader_mode": "lissajous"})

    def in_view(title: str) -> bool:
        chart = _charts(page).get(title)
        if chart is None or len(chart["data"][0]) < 10:
            return False
        t = [v for v in chart["data"][0] if v is not None]
        lo, hi = chart["x_range"]
        return lo is not None and lo <= t[-1] <= hi + 0.5 and hi - lo >= 2.0

    tracking = ("Tracking error", "Age of the agent's sample")
    for other in ("A/B", "Delay", "A/B"):
        _tab(page, "Tracking")
        _wait_for(lambda: all(in_view(c) for c in tracking), timeout_s=30)
        _tab(page, other)
        time.sleep(3.0)  # the hidden charts' data moves on meanwhile
        if other == "A/B":
            _wait_for(lambda: in_view("A/B: tracking error of both followers"), timeout_s=30)
            ab = _charts(page)["A/B: tracking error of both followers"]
            assert ab["labels"][3] == "compare - main (mm)"
            rows = zip(*ab["data"][1:4], strict=True)
            d = [(b - a, c) for a, b, c in rows if None not in (a, b, c)]
            assert d and all(abs(x - c) < 1e-6 for x, c in d)  # the difference drawn
    _tab(page, "Tracking")
    _wait_for(lambda: all(in_view(c) for c in tracking), timeout_s=30)
    _api(playground, "PUT", "/api/config", json={"compare": None})
    _tab(page, "A/B")

    def ab_empty() -> bool:
        chart = _charts(page).get("A/B: tracking error of both followers")
        return chart is not None and not any(any(s) for s in chart["data"][1:4])

    _wait_for(ab_empty, timeout_s=30)
    _tab(page, "Tracking")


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
    # The header and the view's readout show the replay's clock, not the loop's.
    _wait_for(lambda: page.locator("#status").inner_text().startswith("replay t 0.8 s"))
    _wait_for(lambda: _view(page).get_by_text("replay t").count() > 0, timeout_s=20)
    # An API change shows in the page: the replay stopped, a recording started.
    _api(playground, "POST", "/api/pause", json={"paused": False})
    _api(playground, "POST", "/api/replay", json={"id": None})
    _wait_for(lambda: not page.locator("#replaybar").is_visible())
    _api(playground, "POST", "/api/record", json={"on": True})
    _wait_for(lambda: "Stop recording" in record.inner_text())
    _api(playground, "POST", "/api/record", json={"on": False})
    _wait_for(lambda: "Stop recording" not in record.inner_text())


def test_the_header_shows_recording_lengths_as_the_server_has_them(page, playground):
    """The button's and the list's length of a recording in progress follow the server's
    (the list showed 7.8 s of a 24.5 s recording, the button 2.9 s at 10 s), and the list's
    final length is the server's."""
    import re

    wait_for_robots(page)
    _api(playground, "POST", "/api/record", json={"on": True})
    _wait_for(lambda: _api(playground, "GET", "/api/state")["recording"]["t_s"] > 3.0, 30)
    page.locator("#rec-live").wait_for(timeout=20_000)
    js = "() => [document.getElementById('record').textContent, " \
         "document.getElementById('rec-live').textContent]"  # fmt: skip
    stale = []
    for _ in range(12):
        # The page is read at some instant between the two server readings.
        before = _api(playground, "GET", "/api/state")["recording"]["t_s"]
        button, live = page.evaluate(js)
        after = _api(playground, "GET", "/api/state")["recording"]["t_s"]
        shown = float(re.search(r"\(([0-9.]+) s\)", button).group(1))
        for x in (shown, float(live)):
            assert x <= after + 0.05, (x, before, after)  # never ahead of the server
            stale.append(before - x)  # how much older than the server's when asked
        time.sleep(0.3)
    # The page polls 4 times a second and rounds to 0.1 s: about 0.5 s old at the median
    # (the list's entry stood still at its length when listed, the button 7 s behind).
    stale.sort()
    assert stale[len(stale) // 2] <= 1.0 and stale[-1] <= 2.0, stale
    _api(playground, "POST", "/api/record", json={"on": False})
    rec = _api(playground, "GET", "/api/recordings")[0]
    entry = page.locator(f"#recordings .rec[data-id='{rec['id']}']")
    want = f"{rec['duration_s']:.1f} s"
    # Wait for the finished entry: the live one can already read the final length.
    _wait_for(lambda: entry.count() == 1 and "recording" not in entry.inner_text(), 20)
    assert want in entry.inner_text()


def _orange_pixels(page) -> int:
    """Pixels of the orange wireframe sample arm (orange over the floor or the leader)."""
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
    view = _view(page)
    _tab(page, "View")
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


def _leader_red_pixels(page) -> int:
    """Pixels of the leader's own red (not orange, not a blend with it) in the 3D area."""
    from app.devtools.browser import view_pixels

    x = scene_region(view_pixels(page)).astype(int)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    return int(np.sum((r > g + 60) & (r > b + 60)))


def test_the_leader_shows_through_its_belief_arms(page, playground):
    """Paused, so that nothing moves: with both belief arms on, at least 35 % of the leader's
    red stays in view (the wireframe cages; filled translucent arms left about 20 % of it,
    blurred orange over red into yellow: 0.205 against 0.47-0.56 in one probe each)."""
    wait_for_robots(page)
    _api(playground, "PUT", "/api/config", json={"controller": "drrl", "delay": "paper-low",
                                                 "compare": None})  # fmt: skip
    off = {"sample_arm": False, "estimate_arm": False, "rollout": False}
    _api(playground, "PUT", "/api/view", json=off)
    try:
        page.wait_for_timeout(3000)
        _api(playground, "POST", "/api/pause", json={"paused": True})
        page.wait_for_timeout(3000)
        bare = _leader_red_pixels(page)
        assert bare > 1000, bare  # the leader is in view
        _api(playground, "PUT", "/api/view", json={"sample_arm": True, "estimate_arm": True})
        page.wait_for_timeout(3000)
        _wait_for(lambda: _orange_pixels(page) > 300, timeout_s=30)  # the arms are drawn
        page.wait_for_timeout(1000)
        covered = _leader_red_pixels(page)
        assert covered >= 0.35 * bare, (covered, bare)
    finally:
        _api(playground, "PUT", "/api/view", json=off)
        _api(playground, "POST", "/api/pause", json={"paused": False})


def test_a_lesson_from_the_gui_sets_its_scene(page, playground):
    from app.sim.lessons import lesson

    wait_for_robots(page)
    frame = _view(page)
    _tab(page, "Lessons")
    les = lesson("variance")  # the third of the list
    box = frame.get_by_label("Lesson", exact=True)
    box.click(timeout=60_000)  # the keyboard, as in the delay test: clicks on items are flaky
    box.press("ArrowDown")
    box.press("ArrowDown")
    box.press("Enter")
    _wait_for(lambda: box.input_value() == les.title, timeout_s=20)
    _wait_for(lambda: frame.get_by_text(les.caption[0][:40]).count() > 0, timeout_s=20)
    assert frame.get_by_text("Now: neither").count() > 0  # which one runs: neither yet
    frame.get_by_role("button", name="Show B").click(timeout=30_000)
    _wait_for(lambda: _api(playground, "GET", "/api/config")["delay"] == "paper-var",
              timeout_s=20)  # fmt: skip
    _wait_for(lambda: frame.get_by_text("Now: B").count() > 0, timeout_s=20)
    frame.get_by_role("button", name="Show A").click(timeout=30_000)
    _wait_for(lambda: _api(playground, "GET", "/api/config")["delay"] == "uniform:130:150",
              timeout_s=20)  # fmt: skip
    _wait_for(lambda: frame.get_by_text("Now: A").count() > 0, timeout_s=20)
    assert _api(playground, "GET", "/api/config")["controller"] == "extrapolate"
    # A lesson from the API shows in the GUI: its scene in the controls.
    loss = lesson("loss")
    _api(playground, "POST", "/api/lesson", json={"name": "loss", "variant": "B"})
    _wait_for(lambda: frame.get_by_text("Now: neither").count() > 0, timeout_s=20)  # not A
    _tab(page, "Network")
    want = str(loss.b.patch["loss"])
    packet_loss = frame.locator("label", has_text="Packet loss").get_attribute("for")
    _wait_for(lambda: frame.locator(f"[id='{packet_loss}'] [role=slider]").get_attribute(
        "aria-valuenow") == want, timeout_s=20)  # fmt: skip
    _api(playground, "PUT", "/api/config", json={"delay": "paper-var", "loss": 0.0})


def test_the_delay_charts_show_held_ages_and_packets_and_follow_the_gui(page, playground):
    wait_for_robots(page)
    _api(playground, "PUT", "/api/config", json={"receiver": "resample", "loss": 0.0,
                                                 "delay": "paper-var"})  # fmt: skip
    frame = _view(page)
    _tab(page, "Delay")
    hist, packets = "Sample ages held vs the configured delay", "Packets, last 2 s: arrival (s) "
    packets += "against send"
    _wait_for(lambda: {hist, packets} <= set(_charts(page)), timeout_s=30)
    c = _charts(page)
    assert c[hist]["labels"] == ["age (ms)", "held (10 s)", "configured"]
    assert c[packets]["labels"] == ["sent (s)", "no delay", "arrived", "in flight",
                                    "lost (bottom row)"]  # fmt: skip
    _wait_for(lambda: frame.get_by_text("resample receiver", exact=False).count() > 0, 20)

    def in_flight() -> int:
        d = _charts(page).get(packets)
        return 0 if d is None else sum(v is not None for v in d["data"][3])

    # resample: every draw is delivered at its step (the chart's 2 s, once past what an
    # earlier test's newest receiver sent: the channel is retuned in place, the run goes on)
    _wait_for(lambda: in_flight() == 0, timeout_s=30)
    # The GUI's receiver reaches the simulation, and the charts show what it does: packets
    # in flight, and held samples younger than the per-packet delay.
    _tab(page, "Agent")
    box = frame.get_by_label("Receiver", exact=True)
    box.click(timeout=90_000)
    box.press("ArrowDown")  # resample, newest
    box.press("Enter")
    _wait_for(lambda: _api(playground, "GET", "/api/config")["receiver"] == "newest", 20)
    _wait_for(lambda: in_flight() > 5, timeout_s=30)
    _wait_for(lambda: frame.get_by_text("newest receiver", exact=False).count() > 0, 20)
    # An API change shows: a constant delay is one bin of the configured distribution.
    _api(playground, "PUT", "/api/config", json={"delay": "constant:100"})
    _wait_for(lambda: frame.get_by_text("delay 100 ms", exact=False).count() > 0, 20)
    _wait_for(lambda: max(_charts(page)[hist]["data"][2]) == pytest.approx(1.0), 20)
    _api(playground, "PUT", "/api/config", json={"receiver": "resample", "delay": "paper-var"})
    _tab(page, "Tracking")


def test_torque_bars_from_the_gui_and_gains_after_an_api_change(page, playground):
    wait_for_robots(page)
    _api(playground, "PUT", "/api/config", json={"controller": "drrl", "compare": None})
    frame = _view(page)
    _tab(page, "View")
    _tab(page, "Torques")
    box = frame.get_by_label("Show torques", exact=True)
    box.check(timeout=90_000)
    # The bars for drrl: the nominal torque against each joint's limit, the residual
    # against its bound, in a folder closed at first (open, the tab scrolled).
    frame.get_by_text(TORQUE_TABLES, exact=True).click(timeout=60_000)
    _wait_for(lambda: frame.get_by_text("share of its bound", exact=False).count() > 0, 30)
    assert frame.get_by_text("/ 87 Nm", exact=False).count() > 0  # J1's limit is marked
    torque = _api(playground, "GET", "/api/state")["torque"]
    assert len(torque["nominal_nm"]) == 7 and torque["residual_bound_nm"] is not None
    # Below the bars, the residual's two parts over time, per joint: drrl's learned
    # correction and its hand-written cancel, each a line per joint.
    titles = ("Learned residual per joint (Nm)", "Hand-written cancel per joint (Nm)")

    def residual_drawn() -> bool:
        c = _charts(page)
        return all(t in c and len(c[t]["data"][0]) > 10 for t in titles)

    _wait_for(residual_drawn, 30)
    charts = _charts(page)
    # The shipped residual may be the zero correction (README, "Training"): then its line
    # is drawn flat at zero, and the cancel carries the correction.
    const = shipped_policy()[0].constant_action()
    learned_is_zero = const is not None and not np.any(const)
    # Joints 1-6, as the table (the residual has none on J7); the line above says in words
    # what each part does, the zero correction included.
    if learned_is_zero:
        assert frame.get_by_text("learned part is the zero correction", exact=False).count() > 0
    for title in titles:
        assert charts[title]["labels"][1:] == [f"J{j}" for j in range(1, 7)], title
        values = [v for s in charts[title]["data"][1:] for v in s if v is not None]
        if title.startswith("Learned") and learned_is_zero:
            assert values and all(v == 0.0 for v in values), title
        else:
            assert any(abs(v) > 1e-6 for v in values), title  # a correction, not a flat zero
    # An API change shows: PMDC sets per-joint gains, and they appear beside the bars.
    _api(playground, "PUT", "/api/config", json={"controller": "pmdc"})
    _wait_for(lambda: frame.get_by_role("columnheader", name="kp").count() > 0, 30)
    assert _api(playground, "GET", "/api/state")["gains"] is not None
    box.uncheck()
    _wait_for(lambda: frame.get_by_text("share of the limit", exact=False).count() == 0, 20)
    _tab(page, "Tracking")
    _api(playground, "PUT", "/api/config", json={"controller": "extrapolate"})


def test_slow_motion_from_the_gui_reaches_the_simulation_and_api_changes_show(page, playground):
    wait_for_robots(page)
    frame = _view(page)
    _tab(page, "Run")
    slider = frame.locator("label", has_text="Slow motion").get_attribute("for", timeout=60_000)
    thumb = frame.locator(f"[id='{slider}'] [role=slider]")
    thumb.focus()
    thumb.press("ArrowLeft")  # the keyboard, as a user could: 0.05 a press
    thumb.press("ArrowLeft")
    _wait_for(lambda: _api(playground, "GET", "/api/config")["sim_speed"] == pytest.approx(0.9))
    _api(playground, "PUT", "/api/config", json={"sim_speed": 0.3})
    _wait_for(lambda: thumb.get_attribute("aria-valuenow") == "0.3", timeout_s=20)
    _tab(page, "Tracking")
    _wait_for(lambda: frame.get_by_text("slow motion 0.3x", exact=False).count() > 0, 30)
    # Simulated time runs at 0.3 of the wall clock.
    t0, w0 = _api(playground, "GET", "/api/state")["t"], time.monotonic()
    time.sleep(3.0)
    rate = (_api(playground, "GET", "/api/state")["t"] - t0) / (time.monotonic() - w0)
    assert 0.2 < rate < 0.35, rate
    _api(playground, "PUT", "/api/config", json={"sim_speed": 1.0})


def _number_box(frame, label: str):
    """The number box beside the slider labelled ``label``."""
    row = frame.locator("div:has(> div > p > label)", has=frame.locator("label", has_text=label))
    return row.locator("input.mantine-NumberInput-input").last


NOTE_JS = """() => {
    const e = document.getElementById('drrl-refused');
    return e && e.checkVisibility() ? e.innerText : '';
}"""
"""The note beside the GUI's boxes ("" while hidden), read in one call."""


SELECTED_ALL_JS = """b => b.ownerDocument.activeElement === b && b.selectionStart === 0
    && b.selectionEnd === b.value.length"""
"""Whether the box has the focus and all of its text selected."""


def _type_into(page, box, text: str, leave: bool = True) -> None:
    """Click into ``box`` (an element handle), replace its text by typing ``text`` key by
    key and, with ``leave``, Tab out of it, as a user would: one who looks that the old text
    is highlighted before typing. (In a failing run the keys of "-0.5" went into the middle
    of the old "0.95" and left "0.59": the selection was gone, likely dropped by the redraw
    the server's echo of the previous change makes.)"""
    box.click(force=True, timeout=60_000)
    deadline = time.monotonic() + 10.0
    while box.is_enabled():  # (a spectator's disabled box takes no selection, nor keys)
        page.keyboard.press("Control+a")
        time.sleep(0.2)  # (an echo on its way redraws within a frame or two)
        if box.evaluate(SELECTED_ALL_JS):
            break
        assert time.monotonic() < deadline, f"could not select the box's text {box.input_value()!r}"
        box.click(force=True, timeout=60_000)
    else:
        page.keyboard.press("Control+a")
    page.keyboard.type(text, delay=50)
    if leave:
        page.keyboard.press("Tab")


def test_refused_gui_input_says_what_and_why(page_at_its_own_rate, playground):
    """The boxes beside the sliders put back a keystroke past the range or the decimals, and
    clamp on leaving, without a word (loss "2", "-0.5", "0.999", "0.125"; slow motion "abc"):
    the page says what was refused and why, beside the box and in the header."""
    page = page_at_its_own_rate
    wait_for_robots(page)
    frame = _view(page)
    _tab(page, "Network")
    # One lookup of the box (a locator repeats its :has() search for every key).
    loss = _number_box(frame, "Packet loss").element_handle(timeout=60_000)
    cases = {
        "2": "Packet loss: 2 is above its maximum 0.95",
        "-0.5": "Packet loss: negative values are below its minimum 0",
        "0.999": "is above its maximum 0.95",  # as typed, or when the box clamps it on leaving
        "0.125": "Packet loss: 0.125 has more decimals than the control takes",
    }
    for typed, why in cases.items():
        _type_into(page, loss, typed)
        try:
            _wait_for(lambda w=why: w in frame.evaluate(NOTE_JS), timeout_s=20)
        except AssertionError as e:  # which case, and what the page said instead
            raise AssertionError(f"typed {typed!r}: no note {why!r}; the note: "
                                 f"{frame.evaluate(NOTE_JS)!r}, the box: "
                                 f"{loss.input_value()!r}") from e  # fmt: skip
        assert why in page.locator("#refused").inner_text()

        # The box shows the value in force (a refused "2" once left it at 0 while the loop
        # ran at 0.95).
        def shows_the_value_in_force() -> bool:
            return float(loss.input_value()) == _api(playground, "GET", "/api/config")["loss"]

        _wait_for(shows_the_value_in_force, timeout_s=20)
    assert _api(playground, "GET", "/api/config")["loss"] <= 0.95
    # The uniform delay's ends, shown as numbers and typed from the keyboard (a range slider
    # showed neither and took no key): the preset becomes custom, U(200, 300) ms, the min
    # left where it was while "3" and "30" pass below it.
    _api(playground, "PUT", "/api/config", json={"delay": "paper-high"})
    top = _number_box(frame, "Delay max (ms)")
    _wait_for(lambda: _number_box(frame, "Delay min (ms)").input_value() == "200", timeout_s=30)
    assert top.input_value() == "240"
    _type_into(page, top.element_handle(timeout=60_000), "300")
    try:
        _wait_for(lambda: _api(playground, "GET", "/api/config")["state_delay_ms"] == [200, 300],
                  timeout_s=20)  # fmt: skip
    except AssertionError as e:  # what the box, the server and the page held instead
        cfg = _api(playground, "GET", "/api/config")
        raise AssertionError(f"typed '300' into the max: the box {top.input_value()!r}, the "
                             f"delay {cfg['delay']!r} {cfg['state_delay_ms']}, the note "
                             f"{frame.evaluate(NOTE_JS)!r}") from e  # fmt: skip
    assert _api(playground, "GET", "/api/config")["delay"] == "uniform:200:300"
    _api(playground, "PUT", "/api/config", json={"delay": "paper-var"})
    # What was refused is said for a while, then goes by itself.
    _wait_for(lambda: page.locator("#refused").inner_text() == "", timeout_s=20)
    _tab(page, "Run")
    slow = _number_box(frame, "Slow motion").element_handle(timeout=60_000)
    _type_into(page, slow, "abc", leave=False)
    _wait_for(lambda: "Slow motion: " in (n := frame.evaluate(NOTE_JS)) and "is not a number" in
              n, timeout_s=20)  # fmt: skip
    assert _api(playground, "GET", "/api/config")["sim_speed"] == pytest.approx(1.0)
    _api(playground, "PUT", "/api/config", json={"loss": 0.0})


TITLE_FIT_JS = """(titles) => {
    const label = [...document.querySelectorAll('label')].find(
        l => l.textContent.trim() === 'Lesson');
    const input = [...label.closest('div:has(input)').querySelectorAll('input')].find(
        i => i.type !== 'hidden');
    const cs = getComputedStyle(input);
    const ctx = document.createElement('canvas').getContext('2d');
    ctx.font = cs.font;
    const room = input.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight);
    return titles.filter(t => ctx.measureText(t).width > room).map(t => [t, room]);
}"""
"""The lesson titles wider than the Lesson dropdown's text room (in the box's own font)."""


def test_lesson_titles_fit_their_dropdown(page, playground):
    wait_for_robots(page)
    _tab(page, "Lessons")
    view = _view(page)
    _wait_for(lambda: view.locator("label", has_text="Lesson").count(), 30)
    assert view.evaluate(TITLE_FIT_JS, [les.title for les in lessons.LESSONS]) == []


CONTROL_TABS = {
    "Agent": ("Controller", "Compare with", "Receiver", "Follower plant"),
    "Network": ("State delay", "Delay min (ms)", "Delay max (ms)", "Obs. delay (ms)",
                "Action delay (ms)", "Packet loss"),
    "Leader": ("Mode", "Speed", "Overlay the robots"),
    "View": ("Arm at its sample", "Arm at its estimate", "Estimator's rollout", "Compare arm",
             "Show torques"),
    "Run": ("Slow motion", "Paused", "Step (4 ms)", "Reset", *FAULT_BUTTONS, "Clear faults"),
    "Lessons": ("Lesson", "Show A", "Show B"),
}  # fmt: skip
"""Every control of the GUI, by tab (what the layout test checks is on screen)."""


CHART_TABS = ("Tracking", "A/B", "Torques", "Delay")
TAB_ROWS_JS = """(groups) => groups.map(names => [...document.querySelectorAll('[role=tab]')]
    .filter(e => names.includes(e.textContent.trim()) && e.getClientRects().length)
    .map(e => Math.round(e.getBoundingClientRect().top)))"""
"""The top of each visible tab of each group named: one row when the tops agree."""


LAYOUT_JS = """async ({labels, titles}) => {
    await new Promise(r => setTimeout(r, 300));  // the tab just opened draws its controls
    // The deepest visible element whose text is t (a label, a button's text).
    const find = (t, exact) => [...document.querySelectorAll('*')].filter(e => {
        const s = e.textContent.trim();
        return (exact ? s === t : s.includes(t)) && e.getClientRects().length > 0 &&
            ![...e.children].some(c => (exact ? c.textContent.trim() === t
                                              : c.textContent.includes(t)));
    })[0];
    const box = e => { if (!e) return null; const r = e.getBoundingClientRect();
                       return [r.left, r.top, r.right, r.bottom]; };
    const items = labels.map(l => [l, box(find(l, true))]);
    items.push(['the readout', box(find('resets after divergence', false))]);
    for (const t of titles) {
        const u = [...document.querySelectorAll('.uplot')].find(
            e => e.querySelector('.u-title')?.textContent === t && e.getClientRects().length);
        items.push(['the chart ' + t, box(u)]);
    }
    return {w: innerWidth, h: innerHeight, items};
}"""
"""The boxes (in the view's frame) of the controls named, the readout and the charts."""


def test_the_layout_shows_controls_readout_and_both_charts_without_scrolling(page, playground):
    """At 1280 x 800 every control of each tab, and at 1920 x 1080 too the readout and both
    charts, inside the window (the panels unscrolled); legends naming every colour."""
    wait_for_robots(page)
    frame = view = _view(page)
    titles = ["Tracking error", "Age of the agent's sample"]
    chart_heights = {}
    try:
        for w, h in ((1280, 800), (1920, 1080)):
            page.set_viewport_size({"width": w, "height": h})
            page.wait_for_timeout(2000)
            # The view's frame fills the window below the header.
            b = page.locator("#view").bounding_box(timeout=60_000)
            assert b["y"] + b["height"] <= h + 1 and b["x"] + b["width"] <= w + 1
            # The page reports its window; the view sizes the charts for it.
            size = [w, h]
            _wait_for(lambda s=size: _api(playground, "GET", "/api/view")["window_px"] == s, 20)
            _tab(page, "Tracking")
            if w == 1920:
                # The charts take the taller window's room: the lower one ends in the
                # bottom fifth of the view, not above empty space (the lecture issue).
                def low_enough() -> bool:
                    out = view.evaluate(LAYOUT_JS, {"labels": [], "titles": titles})
                    r = dict(out["items"])["the chart " + titles[1]]
                    return r is not None and r[3] >= 0.8 * out["h"]

                _wait_for(low_enough, 30)
            out = view.evaluate(LAYOUT_JS, {"labels": [], "titles": titles})
            r = dict(out["items"])["the chart " + titles[0]]
            chart_heights[w] = r[3] - r[1]
            # Each panel's tabs on one row (six control tabs wrapped even at 1920 px).
            rows = view.evaluate(TAB_ROWS_JS, [list(CONTROL_TABS), list(CHART_TABS)])
            counts = (len(CONTROL_TABS), len(CHART_TABS))
            assert all(len(set(tops)) == 1 and len(tops) == n
                       for tops, n in zip(rows, counts, strict=True)), (w, rows)  # fmt: skip
            # Every tab's controls at the smaller window; the larger one gives the panel more
            # room each way, and what grows with it (the readout, the charts) is checked too.
            for tab, labels in CONTROL_TABS.items() if w == 1280 else [("Agent", ())]:
                _tab(page, tab)
                out = view.evaluate(LAYOUT_JS, {"labels": labels, "titles": titles})
                for what, r in out["items"]:
                    assert r is not None, f"{tab}: {what} is not drawn at {w} x {h}"
                    x0, y0, x1, y1 = r
                    inside = 0 <= x0 and x1 <= out["w"] + 1 and 0 <= y0 and y1 <= out["h"] + 1
                    assert inside, f"{tab}: {what} at {w} x {h} is off screen: {r} in {out}"
        # The Torques tab, its torques on: the line and both charts without scrolling, at
        # both sizes (the window resized while the tab is open: a chart resized while its
        # tab was hidden came back narrow and tall, here and in the Tracking tab alike).
        _api(playground, "PUT", "/api/view", json={"torques": True})
        _tab(page, "Torques")
        torque_titles = ["Learned residual per joint (Nm)", "Hand-written cancel per joint (Nm)"]

        def torques_fit() -> bool:
            out = view.evaluate(LAYOUT_JS, {"labels": [TORQUE_TABLES], "titles": torque_titles})
            boxes = [r for what, r in out["items"] if what != "the readout"]
            return all(r is not None and r[3] <= out["h"] + 1 for r in boxes)

        for w, h in ((1280, 800), (1920, 1080)):
            page.set_viewport_size({"width": w, "height": h})
            _wait_for(torques_fit, timeout_s=20)
    finally:
        _api(playground, "PUT", "/api/view", json={"torques": False})
        page.set_viewport_size(VIEWPORT)
        _tab(page, "Tracking")
        _tab(page, "Agent")
    assert chart_heights[1920] > 1.4 * chart_heights[1280], chart_heights
    # The legend names every colour of the scene; each chart's legend every series.
    legend = frame.get_by_text("their trails", exact=False).inner_text().lower()
    for colour in ("red", "blue", "purple", "orange", "green"):
        assert colour in legend, colour
    # (the Tracking tab just opened again: its charts come back within a few frames)
    _wait_for(lambda: set(titles) <= set(_charts(page)), timeout_s=20)
    charts = _charts(page)
    for title, c in charts.items():
        assert all(c["labels"]), title
        # The chart whose title is exactly this one ("Tracking error" is also a substring of
        # the A/B chart's title, drawn once its tab has been opened).
        own = frame.locator(".uplot").filter(has=frame.get_by_text(title, exact=True))
        text = own.locator(".u-legend").inner_text()
        assert all(label in text for label in c["labels"]), (title, text)


def test_a_downloaded_recording_uploads_from_the_page_and_replays(page, playground, tmp_path):
    import json

    wait_for_robots(page)
    _api(playground, "POST", "/api/record", json={"on": True})
    _wait_for(lambda: _api(playground, "GET", "/api/state")["recording"]["t_s"] > 1.5, 20)
    rid = _api(playground, "POST", "/api/record", json={"on": False})["id"]
    base = f"http://127.0.0.1:{playground.cfg.port}"
    download = httpx.get(f"{base}/api/recordings/{rid}?format=json", timeout=10).json()
    path = tmp_path / f"{rid}.json"
    path.write_text(json.dumps(download))
    before = {r["id"] for r in _api(playground, "GET", "/api/recordings")}
    page.locator("#loadrec").set_input_files(str(path))  # the page POSTs /api/recordings
    _wait_for(lambda: _api(playground, "GET", "/api/recordings")[0]["id"] not in before, 20)
    new = _api(playground, "GET", "/api/recordings")[0]
    assert new["id"] not in before and new["steps"] == download["steps"] and not new["recording"]
    entry = page.locator(f"#recordings .rec[data-id='{new['id']}']")
    _wait_for(lambda: entry.count() == 1 and entry.locator("button.replay").count() == 1)
    assert "uploaded" in entry.inner_text() and new["uploaded"]  # marked as the copy it is
    assert page.locator("#refused").inner_text() == ""
    entry.locator("button.replay").click()
    _wait_for(lambda: (_api(playground, "GET", "/api/state")["replay"] or {}).get("done"), 30)
    rp = _api(playground, "GET", "/api/state")["replay"]
    assert rp["id"] == new["id"] and rp["max_deviation_rad"] == 0.0 and rp["desync"] == ""
    _api(playground, "POST", "/api/replay", json={"id": None})
    # A malformed file: refused, named in the header, nothing stored.
    download["data"]["follower_q3"].pop()
    path.write_text(json.dumps(download))
    page.locator("#loadrec").set_input_files(str(path))
    refused = page.locator("#refused")
    _wait_for(lambda: "data.follower_q3 has" in refused.inner_text(), 20)
    assert refused.inner_text().startswith("refused: recording upload: ")
    assert _api(playground, "GET", "/api/recordings")[0]["id"] == new["id"]  # none stored


def test_the_api_docs_render_with_the_network_off(page, playground):
    """``/docs`` from the installed Swagger UI: every request that leaves the machine is
    refused, and the page still lists the API's operations."""
    from urllib.parse import urlparse

    ctx = page.context.browser.new_context(viewport=VIEWPORT)
    left = []

    def loopback_only(route):
        if urlparse(route.request.url).hostname in ("127.0.0.1", "localhost"):
            route.continue_()
        else:
            left.append(route.request.url)
            route.abort()

    try:
        ctx.route("**/*", loopback_only)
        docs = ctx.new_page()
        docs.goto(playground.url + "docs", timeout=60_000)
        title = docs.locator(".swagger-ui .info .title")
        title.wait_for(timeout=60_000)
        assert "drrl playground" in title.inner_text()
        docs.locator(".opblock").first.wait_for(timeout=30_000)
        assert docs.locator(".opblock").count() >= 20
        assert left == []
    finally:
        ctx.close()


# -- the target gizmo, dragged with the mouse ---------------------------------------------

GIZMO_RGB = {"x": (255, 32, 96), "y": (32, 223, 128), "z": (32, 128, 255)}
"""The gizmo's axis colours (viser's transform controls, drawn unlit)."""
_CANVAS_JS = """() => { const c = [...document.querySelectorAll('canvas')].sort(
    (a, b) => b.width * b.height - a.width * a.height)[0].getBoundingClientRect();
    const f = window.frameElement.getBoundingClientRect();
    return [f.left + c.left, f.top + c.top, c.width, c.height, f.left, f.top]; }"""
"""The 3D canvas's box in the page (CSS px), and the view's frame's corner."""


def _project(world_m, canvas) -> np.ndarray:
    """A world point's position on the page (CSS px) under the initial camera (viser's
    perspective camera: 75 degrees vertically, z up)."""
    from app.view.viewer import CAMERA_LOOK_AT_M, CAMERA_POSITION_M

    eye, at = np.array(CAMERA_POSITION_M), np.array(CAMERA_LOOK_AT_M)
    f = (at - eye) / np.linalg.norm(at - eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(world_m, dtype=float) - eye
    x0, y0, w, h = canvas[:4]
    t = np.tan(np.radians(75.0) / 2)
    ndc = np.array([d @ r / (d @ f * t * w / h), d @ u / (d @ f * t)])
    return np.array([x0 + (ndc[0] + 1) / 2 * w, y0 + (1 - ndc[1]) / 2 * h])


def _gizmo_handles(page, playground) -> dict:
    """Where the gizmo's handles are on the page: its centre, each arrow's middle and unit
    direction on screen (from the axis colours found along the projected axis), and the
    square of the xy plane between the x and y arrows."""
    from app.devtools.browser import view_pixels
    from app.view.scene import base_offsets_m
    from app.view.viewer import GIZMO_OFFSET_M

    frame = _view(page)
    canvas = frame.evaluate(_CANVAS_JS)
    target = np.array(_api(playground, "GET", "/api/state")["target_m"])
    centre_m = target + base_offsets_m(False)[0] + GIZMO_OFFSET_M
    o = _project(centre_m, canvas)
    rgb = view_pixels(page).astype(int)
    fx, fy = canvas[4], canvas[5]
    out = {"centre": o}
    for axis in ("x", "z"):  # (the y arrow points away from the initial camera)
        colour = GIZMO_RGB[axis]
        step = np.zeros(3)
        step["xyz".index(axis)] = 0.05
        u = _project(centre_m + step, canvas) - o
        u /= np.linalg.norm(u)
        hits = []
        for s in range(4, 200):
            for side in (-2, 0, 2):  # across the line's width
                px = o + s * u + side * np.array([-u[1], u[0]])
                ix, iy = int(round(px[0] - fx)), int(round(px[1] - fy))
                if 0 <= iy < rgb.shape[0] and 0 <= ix < rgb.shape[1]:
                    if np.abs(rgb[iy, ix] - colour).max() < 60:
                        hits.append(s)
        assert len(hits) > 10, (
            f"the gizmo's {axis} arrow is not drawn near {o} ({len(hits)}); "
            + _colour_census(rgb, fx, fy)
        )
        length = float(np.percentile(hits, 95))
        out[axis] = {"middle": o + 0.6 * length * u, "dir": u, "length": length}
    # The square of the xz plane (in the y axis's colour), near the centre.
    ys, xs = np.nonzero(np.abs(rgb - GIZMO_RGB["y"]).max(axis=2) < 80)
    pts = np.stack([xs + fx, ys + fy], axis=1)
    near = pts[np.linalg.norm(pts - o, axis=1) < 130]
    assert len(near) > 8, f"the gizmo's xz square is not drawn near {o} ({len(near)})"
    out["xz"] = near.mean(axis=0)
    return out


def _colour_census(rgb, fx, fy) -> str:
    """Where each gizmo colour is on the page (pixel count and centroid), for a failed find."""
    out = []
    for axis, colour in GIZMO_RGB.items():
        ys, xs = np.nonzero(np.abs(rgb - colour).max(axis=2) < 60)
        where = f" at ({xs.mean() + fx:.0f}, {ys.mean() + fy:.0f})" if len(xs) else ""
        out.append(f"{axis}: {len(xs)} px{where}")
    return f"view {rgb.shape[1]}x{rgb.shape[0]} px, " + ", ".join(out)


def _drag(page, start, offset, steps: int = 12) -> None:
    """The real mouse: press at ``start``, move by ``offset`` (page px) in steps, release."""
    page.mouse.move(*start)
    page.wait_for_timeout(300)  # the hover lights the handle up
    page.mouse.down()
    for i in range(1, steps + 1):
        page.mouse.move(*(np.asarray(start) + np.asarray(offset) * i / steps))
        page.wait_for_timeout(60)
    page.wait_for_timeout(300)
    page.mouse.up()
    page.mouse.move(5, 5)  # off the handle: a hovered handle is drawn in another colour
