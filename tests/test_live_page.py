"""The live report page (docs/live_page.md): the closed loop compiled to WebAssembly runs in
headless Chromium, opened from disk, and gives `rvm1 run`'s numbers to 1e-12 rad at every
step with the gains, parameter set, payload and move changed on the page, with no network
request. Without the toolchain the page is the static one and says how to get the live one."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rvm1.parameters import load
from rvm1.scenarios import run
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.references import Pose, pose_joints
from rvm1.scenarios.reports.results import read_npz

from test_html_report import chromium

pytest.importorskip("plotly", reason="the report needs the plotly package (rvm1[report])")
ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
RVM1 = [sys.executable, "-c", "from rvm1.cli import console; console()"]


def needs_toolchain():
    from rvm1.wasm_build import toolchain
    if toolchain() is None:
        pytest.skip("no WebAssembly toolchain (pip install 'rvm1[web]')")


def rvm1_run(scenario, out):
    proc = subprocess.run([*RVM1, "run", str(scenario), "--out", str(out), "--overwrite"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return Path(out)


def joint_columns(data, key):
    return np.column_stack([data[f"{key}[{i + 1}]"] for i in range(5)])


@pytest.fixture(scope="module")
def paper_page(tmp_path_factory):
    needs_toolchain()
    return rvm1_run(PAPER, tmp_path_factory.mktemp("live") / "paper") / "index.html"


@pytest.fixture(scope="module")
def browser():
    yield from chromium(("browser", "performance"))


def open_live(browser, page):
    from selenium.webdriver.support.ui import WebDriverWait
    browser.get_log("performance")           # drop what earlier pages logged
    browser.get(page.as_uri())
    WebDriverWait(browser, 60).until(lambda d: d.execute_script(
        "return !!(window.rvm1Report && window.rvm1Report.live) || "
        "document.getElementById('live-status').textContent.startsWith('Error');"))
    assert browser.find_element("id", "live-status").text == "ready"


def set_field(browser, element_id, value):
    browser.execute_script("document.getElementById(arguments[0]).value = arguments[1];",
                           element_id, str(value))


def press_run(browser):
    from selenium.webdriver.support.ui import WebDriverWait
    before = browser.execute_script("return window.rvm1Report.live.runs || 0;")
    browser.find_element("id", "live-go").click()
    WebDriverWait(browser, 60).until(lambda d: d.execute_script(
        "return (window.rvm1Report.live.runs || 0) > arguments[0] || !!window.rvm1Report.live.error;", before))
    assert browser.execute_script("return window.rvm1Report.live.error;") is None
    last = browser.execute_script("""
        const o = window.rvm1Report.live.last;
        return {q: Array.from(o.q), q_ref: Array.from(o.q_ref), K: o.K, rc: o.rc, metrics: o.metrics};""")
    K = last["K"]
    return last, np.reshape(last["q"], (K, 5)), np.reshape(last["q_ref"], (K, 5))


def network_requests(browser, page):
    """URLs the page requested besides itself (CDP Network.requestWillBeSent)."""
    urls = []
    for entry in browser.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    resources = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name);")
    return [u for u in urls if u != page.as_uri()] + resources


@pytest.mark.slow
def test_changed_kp1_gives_rvm1_runs_numbers_with_no_network_request(browser, paper_page, tmp_path):
    open_live(browser, paper_page)
    # the recorded run, repeated in the page: the npz of rvm1 run to 1e-12 rad
    last, q, q_ref = press_run(browser)
    cad = read_npz(paper_page.parent / "cad.npz")
    assert last["rc"] == 0 and q.shape == joint_columns(cad, "q").shape
    assert np.abs(q_ref - joint_columns(cad, "q_ref")).max() < 1e-13
    assert np.abs(q - joint_columns(cad, "q")).max() < 1e-12
    summary = {r["name"]: r for r in json.loads((paper_page.parent / "summary.json").read_text())["runs"]}
    for key in ("rms_joint_error", "max_joint_error", "max_tool_error", "final_tool_error"):
        assert last["metrics"][key] == pytest.approx(summary["cad"][key], rel=1e-9), key

    # K_P of joint 1 changed on the page against rvm1 run of a scenario with that gain
    text = PAPER.read_text().replace("Kp = [18, 56", "Kp = [30, 56")
    text = text[:text.index('[[run]]\nname = "solid"')]
    (tmp_path / "kp.toml").write_text(text)
    expected = read_npz(rvm1_run(tmp_path / "kp.toml", tmp_path / "kp") / "cad.npz")
    kp1 = browser.find_element("id", "live-Kp-1")          # typed, as a person would
    kp1.clear()
    kp1.send_keys("30")
    last, q, _ = press_run(browser)
    assert np.abs(q - joint_columns(expected, "q")).max() < 1e-12
    assert np.abs(q - joint_columns(cad, "q")).max() > 1e-3        # the gain did change the run
    assert network_requests(browser, paper_page) == []


@pytest.mark.slow
def test_parameter_set_payload_and_move_changed_on_the_page(browser, paper_page):
    open_live(browser, paper_page)
    spec = load_scenario(PAPER).runs[0]
    end = (0.18, 0.2, 0.0)
    plant = load("solid").replace(payload=0.5)
    expected = run(spec.replace(plant_params=plant, final=Pose(end, spec.final.rpy_deg), move_time=0.7,
                                controller_params={"Kp": [18, 56, 20, 40, 6], "Kd": [2, 8, 6, 2, 1]}))
    assert expected.status == "ok", expected.message
    browser.execute_script("const s = document.getElementById('live-set'); s.value = 'solid';"
                           "s.dispatchEvent(new Event('change'));")
    for element_id, value in (("live-payload", 0.5), ("live-end-0", end[0]), ("live-end-1", end[1]),
                              ("live-end-2", end[2]), ("live-move", 0.7), ("live-Kd-3", 6)):
        set_field(browser, element_id, value)
    _, q, q_ref = press_run(browser)
    assert np.abs(q_ref - joint_columns(expected.signals, "q_ref")).max() < 1e-13
    assert np.abs(q - joint_columns(expected.signals, "q")).max() < 1e-12


@pytest.mark.slow
def test_page_inverse_kinematics_is_rvm1s(browser, paper_page, rng):
    open_live(browser, paper_page)
    robot = load("cad")
    geo = {"a23": robot.a23, "a34": robot.a34, "S5": robot.S5, "p_z": robot.p_z}
    for _ in range(20):
        phi = rng.uniform(-2.5, 2.5)
        r, z, yaw = rng.uniform(0.12, 0.3), rng.uniform(-0.08, 0.15), rng.uniform(-90, 90)
        pose = Pose((r * np.cos(phi), r * np.sin(phi), z), (180.0, 0.0, yaw))
        for elbow in ("up", "down"):
            page_q = browser.execute_script(
                "return window.rvm1Report.live.inverse(arguments[0], arguments[1], arguments[2], 'pose');",
                geo, {"position": list(pose.position), "rpy_deg": list(pose.rpy_deg)}, elbow)
            assert np.abs(np.array(page_q) - pose_joints(robot, pose, elbow)).max() < 1e-12


@pytest.mark.slow
def test_a_bad_field_is_named_on_the_page(browser, paper_page):
    open_live(browser, paper_page)
    set_field(browser, "live-payload", "-1")
    browser.find_element("id", "live-go").click()
    assert "payload mass" in browser.find_element("id", "live-status").text
    set_field(browser, "live-payload", "0")
    set_field(browser, "live-end-0", "2")
    browser.find_element("id", "live-go").click()
    assert "final pose: out of reach" in browser.find_element("id", "live-status").text


@pytest.mark.slow
def test_without_the_toolchain_the_page_is_static_and_says_how(tmp_path, monkeypatch):
    import rvm1.wasm_build
    from rvm1.scenarios.reports.page import write_html_report
    from results_fixture import paper_results
    monkeypatch.setattr(rvm1.wasm_build, "toolchain", lambda: None)
    folder, _ = paper_results(tmp_path / "paper", step=1e-3 / 2)
    text = write_html_report(folder).read_text(encoding="utf-8")
    assert "pip install &#x27;rvm1[web]&#x27;" in text and "rvm1-wasm" not in text


@pytest.mark.slow
def test_a_failed_compile_names_the_command_and_the_page_stays_static(tmp_path, monkeypatch):
    import rvm1.wasm_build
    from rvm1.scenarios.reports.live import live_parts
    from rvm1.scenarios.reports.replay import tracks_from_results
    from results_fixture import paper_results
    monkeypatch.setattr(rvm1.wasm_build, "toolchain", lambda: [sys.executable, "-c", "raise SystemExit(3)"])
    with pytest.raises(rvm1.wasm_build.WasmBuildError, match="compiling the WebAssembly module failed"):
        rvm1.wasm_build.build_wasm(tmp_path / "build")
    monkeypatch.setattr(rvm1.wasm_build, "wasm_path", lambda out_dir=None: tmp_path / "absent.wasm")
    _, results = paper_results(tmp_path / "paper", step=5e-4)
    parts = live_parts(tracks_from_results(results), [])
    assert parts["data"] is None and "could not be made" in parts["note"]


@pytest.mark.slow
def test_every_law_with_a_gain_vector_runs_in_the_page_as_in_rvm1_run(browser, tmp_path):
    """PID + G (integral state, G of the controller's model), computed torque with another
    set's model (inverse dynamics in C), LQR and PD + G, each against its npz to 1e-12 rad;
    PD + G on another plant than its model set takes the model's G."""
    needs_toolchain()
    text = PAPER.read_text()
    text = text[:text.index("[[run]]")].replace("duration = 1.5", "duration = 0.3")
    text = text[:text.index("[controller_params]")] + text[text.index("[initial]"):]   # each law's defaults
    text += ('[[run]]\nname = "pid"\ncontroller = "pid_gravity"\nplant_params = "cad"\n'
             'controller_model = "solid"\n[run.controller_params]\nKi = [5, 5, 5, 5, 1]\n\n'
             '[[run]]\nname = "ct"\ncontroller = "computed_torque"\nplant_params = "solid"\n'
             'controller_model = "cad"\n\n'
             '[[run]]\nname = "lqr"\ncontroller = "lqr"\nplant_params = "cad"\n\n'
             '[[run]]\nname = "pd"\ncontroller = "pd_gravity"\nplant_params = "cad"\ncontroller_model = "cad"\n')
    (tmp_path / "laws.toml").write_text(text)
    folder = rvm1_run(tmp_path / "laws.toml", tmp_path / "laws")
    page = folder / "index.html"
    open_live(browser, page)
    assert browser.execute_script("return Array.from(document.getElementById('live-run').options)"
                                  ".map(o => o.text);") == ["pid", "ct", "lqr", "pd"]
    for k, name in enumerate(("pid", "ct", "lqr", "pd")):
        browser.execute_script("const s = document.getElementById('live-run'); s.value = arguments[0];"
                               "s.dispatchEvent(new Event('change'));", str(k))
        last, q, _ = press_run(browser)
        expected = joint_columns(read_npz(folder / f"{name}.npz"), "q")
        assert last["rc"] == 0 and q.shape == expected.shape, name
        assert np.abs(q - expected).max() < 1e-12, name
    # lqr's gain is designed from its plant's set: another plant is refused, naming why
    browser.execute_script("const s = document.getElementById('live-run'); s.value = '2';"
                           "s.dispatchEvent(new Event('change'));"
                           "document.getElementById('live-set').value = 'solid';")
    browser.find_element("id", "live-go").click()
    assert "designed from its plant's set" in browser.find_element("id", "live-status").text
    browser.execute_script("const s = document.getElementById('live-run'); s.value = '3';"
                           "s.dispatchEvent(new Event('change'));")
    # pd's G came from the plant (the same set as its model); on another plant (solid with
    # a payload: another G) it is the cad model's, as rvm1 run sets the controller up
    browser.execute_script("const s = document.getElementById('live-set'); s.value = 'solid';"
                           "s.dispatchEvent(new Event('change'));")
    set_field(browser, "live-payload", 0.5)
    _, q, _ = press_run(browser)
    spec = load_scenario(tmp_path / "laws.toml").runs[3].replace(plant_params=load("solid").replace(payload=0.5))
    expected, plant_g = run(spec), run(spec.replace(controller_model=None))
    assert expected.status == "ok" and plant_g.status == "ok"
    assert np.abs(q - joint_columns(expected.signals, "q")).max() < 1e-12
    assert np.abs(q - joint_columns(plant_g.signals, "q")).max() > 1e-6
