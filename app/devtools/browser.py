"""A headless Chromium on the playground page (Playwright for Python, Debian's chromium).

Shared by the browser test (which also writes docs/playground.png when
``DRRL_SCREENSHOT_DIR`` is set) and ``drrl bench --serve``, so the screenshot and the
benchmark's browser load come from the code the test checks.
Playwright is a development dependency: it is imported only when a browser is wanted.
"""

from __future__ import annotations

import base64
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from app.view import gui

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    # A software-rendered frame on a busy machine can outlast the GPU watchdog, which then
    # kills the GPU process: WebGL's context is lost and the view stops applying updates.
    "--disable-gpu-watchdog",
)
GL_WATCH_JS = """window.addEventListener('webglcontextlost',
  () => { window.__drrlGlLost = (window.__drrlGlLost || 0) + 1; }, true);
(function tick() { window.__drrlFrames = (window.__drrlFrames || 0) + 1;
                   requestAnimationFrame(tick); })();"""
"""In every frame of the page: counts lost WebGL contexts (:func:`gl_contexts_lost`) and
painted animation frames (:func:`page_frames`)."""
CAP_WARM_S = 10.0
"""A capped page paints at its own rate for its document's first seconds (viser's client,
loaded at the cap, settled on a washed-out scene: :data:`FPS_CAP_JS`)."""

FPS_CAP_JS = """(fps, WARM_MS) => {
  // requestAnimationFrame's callbacks run at most window.__drrlMaxFps times a second (0: no
  // cap): the frames between are skipped (cancel still cancels a callback).
  // (uncapped() keeps its choice across a reload in the tab's session storage)
  let kept = null;
  try { kept = sessionStorage.getItem("drrlMaxFps"); } catch (e) { /* an opaque origin */ }
  window.__drrlCapFps = fps;
  window.__drrlMaxFps = kept === null ? fps : Number(kept);
  const raf = window.requestAnimationFrame.bind(window);
  // Between allowed frames the callbacks wait on one timer, not on the next frame: a frame
  // asked for at every vsync kept Chromium's compositor (its GPU process) ticking at 60 Hz,
  // 0.55 of a core at 1 frame a second, 0.38 on the timer. They run together, in one frame.
  const waiting = new Map();
  let open = -1e9, next = 1, frame = null, timer = null;
  const flush = (t) => {
    frame = null;
    // Uncapped for a document's first WARM_MS: viser's client, loaded at 0.5-1 frames a
    // second, settled on a washed-out scene for the page's life (the robots' colours
    // faded below the tests' thresholds: 4 of them failed in one run, from the first on).
    const cap = t < WARM_MS ? 0 : window.__drrlMaxFps;
    const wait = cap > 0 ? open + 1000 / cap - 2 - t : 0;  // (timestamps jitter by 1 ms)
    if (wait > 0) {
      timer = setTimeout(() => { timer = null; frame = raf(flush); }, wait);
      return;
    }
    open = t;
    const due = [...waiting.values()];
    waiting.clear();
    for (const cb of due) {
      try { cb(t); } catch (e) { setTimeout(() => { throw e; }); }
    }
  };
  window.requestAnimationFrame = (cb) => {
    const id = next++;
    waiting.set(id, cb);
    if (frame === null && timer === null) frame = raf(flush);
    return id;
  };
  window.cancelAnimationFrame = (id) => { waiting.delete(id); };
}"""
"""Caps a page's painting rate (the tests'). Chromium's software renderer otherwise paints
as often as a core allows, and viser's client applies the server's messages in those same
frames: the page's scripts, the server and the tests wait behind the paint. A person's
browser is left alone. Measured with the playground's server and one capped page, idle, 2
cores: the server's simulation, Chromium's renderer and its GPU process 0.62 + 0.16 + 0.55
cores when a skipped frame was asked for again at every vsync; 0.49 + 0.12 + 0.38 on the
timer."""
VIEWPORT = {"width": 1280, "height": 900}
GUI_PANEL_PX = 360
"""Viser's control panel, docked on the right (with a margin)."""
CHARTS_PANEL_PX = gui.CHARTS_PANEL_PX + 20
"""The readout and charts panel, docked on the left (with a margin)."""


def cap_fps(target, max_fps: float) -> None:
    """Every page a Playwright page or browser context ``target`` loads from now on (their
    iframes too) paints at most ``max_fps`` frames a second (:data:`FPS_CAP_JS`)."""
    target.add_init_script(f"({FPS_CAP_JS})({float(max_fps)}, {1000 * CAP_WARM_S});")


def chromium_path() -> str | None:
    """Debian's chromium, if installed (never Playwright's own download)."""
    if Path(CHROMIUM).exists():
        return CHROMIUM
    return shutil.which("chromium")


@contextmanager
def open_page(url: str, timeout_s: float = 60.0, max_fps: float | None = None):
    """A page with ``url`` loaded and the 3D view's canvas present in its iframe; with
    ``max_fps``, its frames (the iframe's too) paint at most that often
    (:data:`FPS_CAP_JS`)."""
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    if exe is None:
        raise RuntimeError(f"no chromium at {CHROMIUM}: install Debian's chromium package")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=list(CHROMIUM_ARGS), headless=True)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            if max_fps is not None:
                cap_fps(page, max_fps)
            page.add_init_script(GL_WATCH_JS)
            page.goto(url, timeout=timeout_s * 1000)
            frame = page.frame_locator("#view")
            frame.locator("canvas").first.wait_for(state="visible", timeout=timeout_s * 1000)
            yield page
        finally:
            browser.close()


_SET_CAP_JS = """(cap) => {
  if (cap === null) sessionStorage.removeItem("drrlMaxFps");
  else sessionStorage.setItem("drrlMaxFps", String(cap));
  window.__drrlMaxFps = cap === null ? window.__drrlCapFps : cap;
}"""


@contextmanager
def uncapped(page):
    """Within the block, the page (and its 3D view) paints at its own rate, not
    ``open_page``'s ``max_fps``, a reload included (what a test of the view's timing
    needs)."""

    def set_cap(cap):
        for f in (page.main_frame, view_frame(page)):
            if f is not None:
                f.evaluate(_SET_CAP_JS, cap)

    set_cap(0)
    try:
        yield page
    finally:
        set_cap(None)


def view_frame(page):
    """The 3D view's frame (viser's client) of the playground page, ``None`` before it loads.
    Its locators skip the iframe's lookup that a ``frame_locator`` repeats on every call."""
    return None if page is None else next((f for f in page.frames if "/viser/" in f.url), None)


def _view_counter(page, name: str) -> int:
    """One of ``GL_WATCH_JS``'s counters in the 3D view's frame (0 before it loads)."""
    frame = view_frame(page)
    return 0 if frame is None else int(frame.evaluate(f"() => window.{name} || 0"))


def gl_contexts_lost(page) -> int:
    """WebGL contexts the 3D view's frame lost since it loaded (0 while it renders)."""
    return _view_counter(page, "__drrlGlLost")


def page_frames(page) -> int:
    """Animation frames the 3D view's frame painted since it loaded (0 without a page)."""
    return _view_counter(page, "__drrlFrames")


_VIEW_BOX_JS = """() => { const r = document.getElementById('view').getBoundingClientRect();
                         return [r.left, r.top, r.right, r.bottom, innerWidth]; }"""


def view_pixels(page) -> np.ndarray:
    """The iframe's current pixels, (H, W, 3) uint8."""
    import io

    from PIL import Image

    # The box from one evaluate and the window from one DevTools capture, cropped here: a
    # locator's box and Playwright's clipped screenshot wait for "stable" frames of the live
    # canvas, 6 s a reading under a software renderer on 2 busy cores against 1.5 s.
    *box, width = page.evaluate(_VIEW_BOX_JS)
    shot = page.context.new_cdp_session(page)
    try:
        png = shot.send("Page.captureScreenshot", {"format": "png", "optimizeForSpeed": True})
    finally:
        shot.detach()
    rgb = np.asarray(Image.open(io.BytesIO(base64.b64decode(png["data"]))).convert("RGB"))
    x0, y0, x1, y1 = (max(0, round(v * rgb.shape[1] / width)) for v in box)  # CSS to pixels
    return rgb[y0:y1, x0:x1]


def scene_region(rgb: np.ndarray) -> np.ndarray:
    """The 3D area of the view: without the panels docked on either side (the controls'
    sliders are blue, the charts' lines red and orange)."""
    return rgb[:, CHARTS_PANEL_PX : max(CHARTS_PANEL_PX + 1, rgb.shape[1] - GUI_PANEL_PX)]


def scene_colours(rgb: np.ndarray) -> dict[str, int]:
    """Pixel counts of the leader's reddish and follower's bluish tints (robots and trails)
    and the number of distinct colours in the 3D area: a blank or unlit canvas has few."""
    x = scene_region(rgb).astype(int)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    reddish = int(np.sum((r > b + 25) & (r > g + 15)))
    bluish = int(np.sum((b > r + 25) & (b > g + 5)))
    quant = (x // 16).reshape(-1, 3)
    distinct = len(np.unique(quant[:, 0] * 256 + quant[:, 1] * 16 + quant[:, 2]))
    return {"reddish": reddish, "bluish": bluish, "distinct": distinct}


def wait_for_robots(page, timeout_s: float = 60.0, min_pixels: int = 400) -> np.ndarray:
    """Wait until both tinted robots are drawn in the view; return its pixels."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        rgb = view_pixels(page)
        c = scene_colours(rgb)
        if c["reddish"] >= min_pixels and c["bluish"] >= min_pixels and c["distinct"] > 30:
            return rgb
        if time.monotonic() > deadline:
            raise TimeoutError(f"the robots did not appear in the 3D view: {c}")
        page.wait_for_timeout(500)


def save_screenshot(page, path: Path) -> Path:
    """The whole page (header and 3D view) as a PNG, palette-quantised to stay small."""
    import io

    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    img = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def dismiss_notifications(page) -> int:
    """Close viser's toasts (e.g. "software WebGL rendering") so a screenshot shows the
    scene; returns how many were closed."""
    buttons = page.frame_locator("#view").locator(".mantine-Notification-root button")
    shown = [
        b for b in (buttons.nth(i) for i in reversed(range(buttons.count()))) if b.is_visible()
    ]  # (the page hides the software-WebGL one itself)
    for b in shown:
        b.click()
    return len(shown)
