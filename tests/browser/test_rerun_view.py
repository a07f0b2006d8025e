"""The live view, checked in a real browser: vlc-server --rerun serve with the shipped model,
one real vlc-actor for four and a half episodes (so the latest is half drawn), then the Rerun web viewer in headless Chromium
(tests/browser/screenshot.mjs, playwright-core). The viewer draws everything on a WebGL
canvas, so what is drawn is read from the screenshot's pixels: the page is not blank, and the
reward plot holds the colours the server gives its series (the latest episode in yellow,
finished ones in red or green) - a loading page or an empty plot has none of them.

`make screenshot` runs this test and keeps the screenshot as docs/rerun-view.png."""

import os
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from vlc_client import server_process
from vlc_client.bus import free_loopback_endpoint
from vlc_service.live_view import FAILED, LATEST, SUCCEEDED

HERE = pathlib.Path(__file__).parent
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")

pytestmark = [
    pytest.mark.slow,  # a real vlc-server, actor and chromium: `make test-all` and `make screenshot`
    pytest.mark.skipif(
        not (pathlib.Path(CHROMIUM).exists() and (HERE / "node_modules" / "playwright-core").is_dir()),
        reason="needs Debian's chromium and tests/browser/node_modules: run `make install-browser`",
    ),
]


def free_port():
    return int(free_loopback_endpoint().rsplit(":", 1)[1])


def near(image, color, tolerance=45):
    """Pixels within `tolerance` of `color` on every channel: (H, W) bool."""
    return (np.abs(image[..., :3].astype(int) - np.array(color)) <= tolerance).all(axis=-1)


def test_the_reward_view_draws_in_a_real_browser(tmp_path):
    web, grpc, endpoint = free_port(), free_port(), free_loopback_endpoint()
    server = server_process.start_server(
        ["--listen", endpoint, "--namespace", "browser", "--server-id", "browser", "--no-follow-models",
         "--rerun", f"serve:{web}:{grpc}", "--rerun-view.frame-every", "5"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        url = None
        for line in server.stdout:
            if "rewards to Rerun:" in line:
                url = line.split("rewards to Rerun:", 1)[1].strip()
            if "vlc-server: serving" in line:
                break
        assert url and url.startswith(f"http://127.0.0.1:{web}/"), url
        actor = subprocess.run(
            [sys.executable, "-m", "vlc_client.actor.cli", "--task", "reach-v3", "--reward", "vlc", "--connect",
             endpoint, "--namespace", "browser", "--actor-id", "reach-0", "--total-steps", "270",
             "--max-episode-steps", "60", "--learning-starts", "269", "--eval-every", "135", "--eval-episodes", "1",
             "--out", str(tmp_path / "actor"), "--rerun", f"connect:rerun+http://127.0.0.1:{grpc}/proxy"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert actor.returncode == 0, actor.stderr[-2000:]
        time.sleep(1.5)  # the server's health table refreshes every second
        shot = tmp_path / "rerun-view.png"
        image, latest, finished = watch_until_drawn(url, shot)
    finally:
        server.terminate()
        server.wait(timeout=30)
    if os.environ.get("VLC_SCREENSHOT_OUT"):
        shutil.copy(shot, os.environ["VLC_SCREENSHOT_OUT"])
    assert image.std() > 10, "a blank page"
    assert latest > 40, f"no latest-episode line drawn ({latest} yellow pixels)"
    assert finished > 40, f"no finished-episode lines drawn ({finished} red/green pixels)"


def drawn_lines(image):
    """Pixels of the latest episode's colour and of finished episodes' in the reward plot."""
    H, W = image.shape[:2]
    left = image[int(0.05 * H) : int(0.6 * H), : int(0.55 * W)]  # the reward plot, above its legend
    return int(near(left, LATEST).sum()), int(near(left, FAILED).sum() + near(left, SUCCEEDED).sum())


def watch_until_drawn(url, shot, settle_s=40, every_s=15, until_s=240):
    """Screenshots of one page, every `every_s` after `settle_s`, until the plot shows both kinds of
    line or `until_s` passes (a busy machine's software WebGL may take minutes to draw the data):
    the last image and its line pixels."""
    from PIL import Image

    browser = subprocess.Popen(
        ["node", str(HERE / "screenshot.mjs"), url, str(shot), str(settle_s), "1600", "1000", str(every_s), str(until_s)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    image, latest, finished = None, 0, 0
    try:
        for line in browser.stdout:
            if line.startswith("screenshot:"):
                image = np.asarray(Image.open(shot).convert("RGB"))  # (H, W, 3)
                latest, finished = drawn_lines(image)
                if latest > 40 and finished > 40:
                    break
    finally:
        browser.terminate()
        _, errors = browser.communicate(timeout=60)
    assert image is not None, f"no screenshot: {errors[-2000:]}"
    return image, latest, finished
