"""Browser report: self-contained, and in a real (headless) Chromium the slider moves the arm
to the run's pose at the slider's time and the cursor on every plot."""

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from rvm1.scenarios.reports.page import ReportError, write_html_report
from rvm1.scenarios.reports.replay import arm_points, read_tracks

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


@pytest.mark.slow
def test_report_without_plotly_says_how_to_install(page, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "plotly.offline", None)
    with pytest.raises(ReportError, match=r"rvm1\[report\]"):
        write_html_report(page.parent, out=page.parent / "other.html")


def chromium(logs=("browser",)):
    """A headless Chromium driven by selenium, logging ``logs`` (``"performance"``: the CDP
    network events), closed when the generator resumes; skips without Chromium."""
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
    opts.set_capability("goog:loggingPrefs", {name: "ALL" for name in logs})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    yield from chromium()


def drawn_arm(driver):
    """Vertices of every line of the arm as last drawn (reference first, then the runs),
    shape (T, 6, 3)."""
    data = driver.execute_script("return window.rvm1Report.drawn;")
    return np.array(data, dtype=float).transpose(0, 2, 1)


def drawn_cursors(driver):
    """Time [s] at each plot's cursor line as drawn: its pixel place read on the plot's axis."""
    return driver.execute_script("""
        return ['fig10', 'fig12', 'fig13'].map(id => {
          const gd = document.getElementById(id), xa = gd._fullLayout.xaxis;
          const line = gd.querySelector('.cursor');
          const drawn = line.getBoundingClientRect().left - gd.getBoundingClientRect().left;
          return line.hidden ? null : xa.p2l(drawn - xa._offset);
        });""")


def cursor_tolerance(driver):
    """One pixel of the time axis [s]."""
    return driver.execute_script(
        "const xa = document.getElementById('fig10')._fullLayout.xaxis;"
        "return Math.abs(xa.p2l(1) - xa.p2l(0));")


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
    np.testing.assert_allclose(drawn_cursors(browser), t, atol=cursor_tolerance(browser))
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors

    shot = tmp_path / "arm.png"
    browser.find_element("id", "arm").screenshot(str(shot))
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=int)
    orange = np.abs(pixels - (255, 127, 14)).sum(axis=2) < 60     # the second run's colour
    blue = np.abs(pixels - (31, 119, 180)).sum(axis=2) < 60
    assert orange.sum() > 50 and blue.sum() > 50, (orange.sum(), blue.sum())
    # playback of the whole run: frames shown per second of the browser's clock, the best
    # of three (on a loaded machine a playback can be starved; plotly's 3D made 2-5)
    rates = []
    for _ in range(3):
        browser.execute_script("delete window.rvm1Report.played; window.rvm1Report.show(0);"
                               "document.getElementById('play').click();")
        WebDriverWait(browser, 60).until(
            lambda d: d.execute_script("return !!window.rvm1Report.played;"))
        assert browser.execute_script("return window.rvm1Report.frame;") == len(times) - 1
        played = browser.execute_script("return window.rvm1Report.played;")
        rates.append(played["frames"] / played["seconds"])
    print("playback [frames/s]:", " ".join(f"{r:.1f}" for r in rates))
    assert max(rates) >= 20, rates        # the page plays at 25 (its fps)
    full = tmp_path / "page.png"
    browser.save_screenshot(str(full))
    assert np.asarray(Image.open(full).convert("L")).std() > 10     # not a blank page


def test_page_has_a_viewport_and_run_colours_stay_distinct(page):
    from rvm1.scenarios.reports.replay import run_colour
    assert "<meta name='viewport' content='width=device-width" in page.read_text(encoding="utf-8")
    colours = [run_colour(k) for k in range(60)]
    assert colours[:2] == ["#1f77b4", "#ff7f0e"]           # the figures' first two
    assert len(set(colours)) == 60
    rgb = np.array([[int(c[i:i + 2], 16) for i in (1, 3, 5)] for c in colours[:20]], float)
    gaps = np.linalg.norm(rgb[:, None] - rgb[None], axis=2) + np.eye(20) * 1e9
    assert gaps.min() > 60                                   # apart on screen, not just in hex


def open_page(browser, page):
    from selenium.webdriver.support.ui import WebDriverWait
    browser.get(page.as_uri())
    WebDriverWait(browser, 60).until(lambda d: d.execute_script("return !!window.rvm1Report;"))
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors


def visibility(browser, name):
    """Every plot's ``visible`` of the traces called ``name``."""
    return browser.execute_script("""
        return ['fig10', 'fig12', 'fig13'].map(id => document.getElementById(id).data
            .filter(t => t.name === arguments[0]).map(t => t.visible === undefined ? true : t.visible));
        """, name)


@pytest.mark.slow
def test_legend_click_hides_the_run_in_every_plot_and_the_controls_stay_in_view(browser, page):
    from selenium.webdriver.support.ui import WebDriverWait
    open_page(browser, page)
    assert all(v and set(v) == {True} for v in visibility(browser, "solid"))
    entry = browser.execute_script("""
        return [...document.querySelectorAll('#fig12 .legend .traces')]
            .find(e => e.textContent === 'solid').querySelector('.legendtoggle');""")
    entry.click()                                       # in fig12's legend, as a user would
    WebDriverWait(browser, 30).until(
        lambda d: all(v and set(v) == {"legendonly"} for v in visibility(d, "solid")))
    assert all(set(v) == {True} for v in visibility(browser, "cad"))
    drawn = "return window.rvm1Report.drawn.map(line => line !== null);"
    assert browser.execute_script(drawn) == [True, True, False]     # reference, cad, solid
    entry.click()
    WebDriverWait(browser, 30).until(
        lambda d: all(set(v) == {True} for v in visibility(d, "solid")))
    # the arm's own legend does the same
    browser.execute_script("return document.querySelector('#arm-legend [data-name=cad]');").click()
    WebDriverWait(browser, 30).until(
        lambda d: all(v and set(v) == {"legendonly"} for v in visibility(d, "cad")))
    assert browser.execute_script(drawn) == [True, False, True]
    # scrolled down to the last plot, the slider is still on screen beside it
    browser.execute_script("document.getElementById('fig13').scrollIntoView({block: 'end'});")
    rects = browser.execute_script("""
        return ['slider', 'fig13'].map(id => document.getElementById(id).getBoundingClientRect())
            .map(r => [r.top, r.bottom]).concat([[0, window.innerHeight]]);""")
    (s_top, s_bottom), (f_top, f_bottom), (_, height) = rects
    assert 0 <= s_top and s_bottom <= height and f_top < height and f_bottom > 0, rects


@pytest.mark.slow
def test_run_names_are_shown_as_text_never_as_markup(browser, page, tmp_path):
    """A run named ``<!--<script>`` once turned the rest of the page into data; one named
    ``<a href=...>`` became a live link in plotly's legend."""
    import dataclasses
    import json
    names = ["<!--<script>", "<a href='https://example.com'>x</a> & co"]
    tracks = [dataclasses.replace(t, name=n) for t, n in zip(read_tracks(page.parent), names)]
    summary = json.loads((page.parent / "summary.json").read_text())
    for row, name in zip(summary["runs"], names):
        row["name"] = name
    odd = write_html_report(page.parent, out=tmp_path / "odd.html", tracks=tracks,
                            summary=summary)
    open_page(browser, odd)
    shown = browser.execute_script("""
        return {legend: [...document.querySelectorAll('#fig10 .legend .traces')].map(e => e.textContent),
                arm: [...document.querySelectorAll('#arm-legend .entry')].map(e => e.textContent),
                links: document.querySelectorAll('.legend a, table a').length,
                table: [...document.querySelectorAll('table tr td:first-child')].map(e => e.textContent)};""")
    assert shown["legend"] == ["reference"] + names == shown["arm"]
    assert shown["table"] == names and shown["links"] == 0


@pytest.mark.slow
def test_a_sweep_writes_a_page_with_its_tables_units_and_figures(tmp_path, browser):
    from rvm1.scenarios.sweeps.study import run_sweep
    (tmp_path / "s.toml").write_text(
        '[sweep]\nscenario = "' + str(Path("scenarios/paper.toml").resolve()) + '"\n'
        'run = "cad"\nduration = 0.02\n[grid]\nkp_scale = [0.5, 1.0]\nkd_scale = [1.0, 2.0]\n')
    run_sweep(tmp_path / "s.toml", tmp_path / "out", workers=0, progress=False)
    page = tmp_path / "out" / "index.html"
    browser.get(page.as_uri())
    assert browser.title == "Sweep s"
    assert browser.execute_script(
        "return document.querySelector('meta[name=viewport]') !== null")
    units = browser.execute_script(
        "return [...document.querySelectorAll('table')[0].querySelectorAll('tbody tr')]"
        ".map(r => [r.cells[0].textContent, r.cells[1].textContent])")
    assert ["rms_joint_error", "mrad"] in units and ["max_tool_error", "mm"] in units
    images = browser.execute_script(
        "return [...document.images].map(i => [i.alt, i.complete && i.naturalWidth > 0])")
    assert {alt for alt, _ in images} >= {"Metric distributions (ok runs)"}
    assert any("grid" in alt for alt, _ in images)          # the heat map
    assert all(loaded for _, loaded in images), images
