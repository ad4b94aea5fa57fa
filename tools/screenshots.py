"""Screenshots of the playground's inspection features for docs/ and the README.

    python tools/screenshots.py [OUT_DIR]      # default: docs

Starts the playground on free ports with one headless Chromium (the code the browser tests
use), then writes ``playground-ab.png`` (an A/B compare follower), ``playground-belief.png``
(the belief arms and the estimator's rollout), ``playground-torques.png`` (the torque
bars of ``drrl``) and ``playground-delay.png`` (the delay charts under a ``newest``
receiver with 10 % loss), each after a few seconds of the scene running.
"""

import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

from app.devtools import free_port
from app.devtools.browser import dismiss_notifications, open_page, save_screenshot, wait_for_robots
from app.web.server import Playground, ServeCfg


def main() -> None:
    # (a function: the simulation process is spawned, and re-imports this file)
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "docs")
    with redirect_stdout(sys.stderr):
        pg = Playground(ServeCfg(port=free_port(), viser_port=free_port()))
    pg.start_in_thread()
    try:
        with open_page(pg.url) as page:
            wait_for_robots(page)
            frame = page.frame_locator("#view")

            def tab(name: str) -> None:  # a tab of the controls or of the charts
                frame.get_by_role("tab", name=name, exact=True).click()

            tab("Leader")
            frame.get_by_label("Overlay the robots", exact=True).check()
            shots = [
                (
                    "playground-ab.png",
                    {"controller": "drrl-nominal", "compare": "hold", "delay": "paper-high"},
                    {},
                ),  # fmt: skip
                (
                    "playground-belief.png",
                    {
                        "controller": "drrl",
                        "compare": None,
                        "delay": "paper-high",
                        "sim_speed": 0.2,
                    },
                    {"sample_arm": True, "estimate_arm": True, "rollout": True},
                ),  # fmt: skip
                (
                    "playground-torques.png",
                    {
                        "controller": "drrl",
                        "delay": "paper-var",
                        "plant": "payload:1",
                        "sim_speed": 1.0,
                    },
                    {"sample_arm": False, "estimate_arm": False, "rollout": False},
                ),  # fmt: skip
                (
                    "playground-delay.png",
                    {
                        "controller": "drrl-nominal",
                        "plant": "nominal",
                        "receiver": "newest",
                        "loss": 0.1,
                    },
                    {},
                ),  # fmt: skip
            ]
            for name, patch, view in shots:
                pg.runner.apply(patch)
                if view:
                    pg.runner.set_view(view)
                if name == "playground-torques.png":
                    tab("View")
                    tab("Torques")
                    frame.get_by_label("Show torques", exact=True).check()
                    page.mouse.move(640, 700)  # no tooltip over the panel
                if name == "playground-delay.png":
                    frame.get_by_label("Show torques", exact=True).uncheck()
                    tab("Network")
                    tab("Delay")
                    time.sleep(6.0)  # the 10 s histogram fills
                time.sleep(6.0)
                dismiss_notifications(page)
                print(save_screenshot(page, out / name))
    finally:
        pg.stop()


if __name__ == "__main__":
    main()
