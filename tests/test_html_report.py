"""Browser report: self-contained, and in a real (headless) Chromium the slider moves the arm
to the run's pose at the slider's time and the cursor on every plot."""

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from rvm1.scenarios.html_report import ReportError, write_html_report
from rvm1.scenarios.replay import arm_points, read_tracks

from results_fixture import shared_paper_results

pytest.importorskip("plotly", reason="the report needs the plotly package (rvm1[report])")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    return write_html_report(shared_paper_results(tmp_path_factory))


@pytest.mark.slow
def test_page_is_self_contained_and_small(page):
    text = page.read_text(encoding="utf-8")
    # no external resource: every script inline, no stylesheet or image links
    assert "<script src" not in text and "<link" not in text and "<img" not in text
    assert page.stat().st_size < 3_000_000        # mailable (plotly.js packed: 1.9 MB)


def test_report_without_plotly_says_how_to_install(page, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "plotly.offline", None)
    with pytest.raises(ReportError, match=r"rvm1\[report\]"):
        write_html_report(page.parent, out=page.parent / "other.html")


@pytest.fixture(scope="module")
def browser():
    if not (Path(CHROMIUM).is_file() and Path(CHROMEDRIVER).is_file()):
        pytest.skip(f"no Chromium: {CHROMIUM} / {CHROMEDRIVER} not found "
                    "(Debian: apt-get install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium not installed")
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="rvm1-chromium-")
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader",
                f"--user-data-dir={profile}", "--window-size=1200,1600"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def drawn_arm(driver):
    """Vertices of every 3D trace as drawn (reference first, then the runs), shape (T, 6, 3)."""
    data = driver.execute_script(
        "return document.getElementById('arm').data.map(t => [t.x, t.y, t.z]);")
    return np.array(data, dtype=float).transpose(0, 2, 1)


def show_frame(driver, k):
    """Move the slider to frame ``k`` with the keyboard, as a user would."""
    from selenium.webdriver.common.keys import Keys
    slider = driver.find_element("id", "slider")
    slider.send_keys(Keys.HOME)
    slider.send_keys(*[Keys.ARROW_RIGHT] * k)
    return driver.execute_script("return window.rvm1Report.frame;")


@pytest.mark.slow
def test_slider_moves_the_arm_to_the_runs_pose_and_the_cursor(browser, page, tmp_path):
    from PIL import Image
    from selenium.webdriver.support.ui import WebDriverWait
    browser.get(page.as_uri())
    WebDriverWait(browser, 60).until(lambda d: d.execute_script("return !!window.rvm1Report;"))
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors
    times = browser.execute_script("return window.rvm1Report.times;")
    assert len(times) > 10
    before = drawn_arm(browser)
    k = len(times) * 2 // 3
    assert show_frame(browser, k) == k
    after = drawn_arm(browser)
    assert np.abs(after - before).max() > 0.01            # the arm moved by centimetres
    tracks = read_tracks(page.parent)
    t = times[k]
    for j, track in enumerate(tracks):
        sample = int(np.argmin(np.abs(track.time - t)))
        assert abs(track.time[sample] - t) < 1e-6
        np.testing.assert_allclose(after[j + 1], arm_points(track.robot, track.q[sample]),
                                   atol=1e-4)             # drawn rounded to 0.1 mm
        np.testing.assert_allclose(after[j + 1][-1], track.columns("p", 3)[sample], atol=1e-4)
    np.testing.assert_allclose(after[0], arm_points(tracks[0].robot, tracks[0].q_ref[sample]),
                               atol=1e-4)
    cursors = browser.execute_script(
        "return ['fig10', 'fig12', 'fig13'].map(id => document.getElementById(id).layout.shapes[0].x0);")
    np.testing.assert_allclose(cursors, t)
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors

    shot = tmp_path / "arm.png"
    browser.find_element("id", "arm").screenshot(str(shot))
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=int)
    orange = np.abs(pixels - (255, 127, 14)).sum(axis=2) < 60     # the second run's colour
    blue = np.abs(pixels - (31, 119, 180)).sum(axis=2) < 60
    assert orange.sum() > 50 and blue.sum() > 50, (orange.sum(), blue.sum())
    browser.find_element("id", "play").click()        # plays on from frame k
    time.sleep(0.5)                                    # 1/fps = 40 ms per frame
    assert browser.execute_script("return window.rvm1Report.frame;") > k
    full = tmp_path / "page.png"
    browser.save_screenshot(str(full))
    assert np.asarray(Image.open(full).convert("L")).std() > 10     # not a blank page
