"""Cost of the live report page's run in headless Chromium (docs/live_page.md).

Writes the paper scenario's results with `rvm1 run` (or takes a results folder written by
it), opens its ``index.html`` from disk in headless Chromium and presses run on the
recorded cad run (1.5 s at 0.1 ms, 15000 steps) ``--repeat`` times. Prints per press the
loop in WebAssembly alone, the whole run (reference, loop, metrics) and the press until
the plots, the arm and the table are redrawn, beside rvm1 run's native loop on the same
run (interleaved), and the largest |q_page - q| against the run's ``cad.npz``.
Target: the page's run < 0.2 s (median of the whole run), on a 2-core machine.

Needs the ``web`` extra (the toolchain), selenium and Chromium with chromedriver.

Usage: python benchmarks/bench_live_page.py [RESULTS_DIR] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rvm1.scenarios import run
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.reports.results import read_npz

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402

TARGET = 0.2   # s per page run
ROOT = Path(__file__).resolve().parents[1]


def browser(profile: str):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                "--disable-background-networking", f"--user-data-dir={profile}"):
        opts.add_argument(arg)
    service = Service(shutil.which("chromedriver") or "/usr/bin/chromedriver")
    return webdriver.Chrome(service=service, options=opts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("results", nargs="?", help="a results folder of scenarios/paper.toml")
    parser.add_argument("--repeat", type=int, default=10)
    args = parser.parse_args()
    print(describe(), f"load {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_live_") as tmp:
        folder = Path(args.results) if args.results else Path(tmp) / "paper"
        if not args.results:
            subprocess.run([sys.executable, "-c", "from rvm1.cli import console; console()", "run",
                            str(ROOT / "scenarios" / "paper.toml"), "--out", str(folder)], check=True,
                           stdout=subprocess.DEVNULL)
        from selenium.webdriver.support.ui import WebDriverWait
        driver = browser(str(Path(tmp) / "profile"))
        try:
            driver.get((folder / "index.html").resolve().as_uri())
            WebDriverWait(driver, 60).until(lambda d: d.execute_script(
                "return !!(window.rvm1Report && window.rvm1Report.live);"))
            # interleaved with rvm1 run's native loop on the same run (wall time), so that
            # the load on the machine weighs on both alike
            spec = load_scenario(ROOT / "scenarios" / "paper.toml").runs[0].replace(loop="native")
            times, native = [], []
            for _ in range(args.repeat):
                times.append(driver.execute_script("""
                    const t0 = performance.now(), o = window.rvm1Report.live.run();
                    return [o.loopSeconds, o.seconds, (performance.now() - t0) / 1000];"""))
                native.append(run(spec).timing["native_loop"])
            q = np.reshape(driver.execute_script("return Array.from(window.rvm1Report.live.last.q);"), (-1, 5))
        finally:
            driver.quit()
        npz = read_npz(folder / "cad.npz")
        dq = np.abs(q - np.column_stack([npz[f"q[{i + 1}]"] for i in range(5)])).max()
    loop, whole, drawn = np.array(times).T
    print(f"page run (cad, 15000 steps), {args.repeat} presses: loop in WebAssembly median "
          f"{np.median(loop) * 1e3:.1f} ms (min {loop.min() * 1e3:.1f}), whole run median "
          f"{np.median(whole) * 1e3:.1f} ms (min {whole.min() * 1e3:.1f}, max {whole.max() * 1e3:.1f}); "
          f"{np.median(loop) / 15000 * 1e6:.2f} us per step")
    print(f"press to redrawn plots, arm and table: median {np.median(drawn) * 1e3:.0f} ms")
    print("per press [ms], loop / whole run / with redraw:",
          ", ".join(f"{a * 1e3:.0f}/{b * 1e3:.0f}/{c * 1e3:.0f}" for a, b, c in times))
    print(f"rvm1 run's native loop, interleaved: median {np.median(native) * 1e3:.1f} ms; "
          f"page loop / native loop = {np.median(loop) / np.median(native):.2f}")
    print(f"max |q_page - q_rvm1_run| = {dq:.3g} rad")
    met = np.median(whole) < TARGET
    print(f"target: whole run < {TARGET} s: {'met' if met else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
