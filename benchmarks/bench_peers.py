"""rvm1 against MuJoCo and Pinocchio on the same work, as paired ratios measured in one run.

Issue 27's targets are printed beside the measured figures (met / not met). Every side runs
the same controller (the paper's PD + gravity compensation, gains of scenarios/paper.toml,
G(q) from the controller's nominal model) on a model written from the same parameter set
(:func:`rvm1.robot_description.to_mjcf` / ``to_urdf``); every model is built before the
timed region; each round calls every side once, in a rotating order (A B C, B C A, ...),
and a ratio is formed within a round, so the machine's drift cancels; the median ratio
is quoted with its min-max over the rounds. CPU time (user + system, this process and the
child processes it waited for) and wall time are both given.

* ``step`` - one communication step of the closed loop (run "cad", 1.5 s at 0.1 ms):
  rvm1's runner (the plant FMU's FMI calls in the loop), a MuJoCo RK4 loop from Python
  with the torque held over the step (as rvm1 holds it), MuJoCo ``rollout`` (its fast
  path: the PD law as actuators and G as gravity compensation, both evaluated at every
  RK4 stage: MuJoCo cannot hold a feedback torque inside ``rollout``), and a Pinocchio
  RK4 loop in Python (torque held). Each trajectory is compared with rvm1's.
* ``process`` - the whole ``rvm1 run scenarios/paper.toml`` (two runs, CSV, npz, four
  figures, GIF, page) against ``mujoco_paper.py`` (the same two runs in MuJoCo with CSV,
  npz and the four figures) and against ``python -c "import control, fmpy"`` (the floor).
* ``montecarlo`` - the Monte Carlo of scenarios/montecarlo_cad.toml: ``run_sweep``
  serially and on two local Dask workers (the cluster's start timed apart), against
  MuJoCo on the same perturbed plants: ``rollout`` (fast path, per-stage torque, each
  plant's own G) on one and two threads, and the held-torque loop with the nominal G
  (timed on ``--held-samples`` plants and scaled to all: it takes ~0.3 s a run).

MuJoCo and Pinocchio come with the bench extra (``pip install -e .[bench]``; the test
extra has them too), Dask with the sweep extra.

Usage::

    python benchmarks/bench_peers.py [--parts step,process,montecarlo] [--rounds 5]
                                     [--samples 200] [--mc-rounds 1] [--held-samples 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import describe
from mujoco_paper import initial_state, pd_controls, pd_model
from peer_loops import mujoco_gravity, mujoco_held_loop, pinocchio_loop, pinocchio_setup

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
MONTECARLO = ROOT / "scenarios" / "montecarlo_cad.toml"


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def cpu_now() -> float:
    """CPU seconds (user + system) of this process and of its waited-for children."""
    own, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def timed(fn):
    """``(cpu [s], wall [s], value)`` of one call of ``fn``."""
    c0, t0 = cpu_now(), time.perf_counter()
    value = fn()
    return cpu_now() - c0, time.perf_counter() - t0, value


def paired(sides: dict, rounds: int) -> dict:
    """Each side's ``{"cpu": [...], "wall": [...], "value": last}`` over ``rounds`` rounds,
    each round calling every side once, the starting side rotating."""
    names = list(sides)
    out = {name: {"cpu": [], "wall": [], "value": None} for name in names}
    for r in range(rounds):
        for name in names[r % len(names):] + names[:r % len(names)]:
            cpu, wall, value = timed(sides[name])
            out[name]["cpu"].append(cpu)
            out[name]["wall"].append(wall)
            out[name]["value"] = value
    return out


def spread(values) -> str:
    """Median [min-max] of ``values``."""
    v = np.asarray(values, dtype=float)
    return f"{np.median(v):.2f} [{v.min():.2f}-{v.max():.2f}]"


def load_text() -> str:
    return f"load average {os.getloadavg()[0]:.2f} / {os.getloadavg()[1]:.2f} (1 / 5 min)"


# ------------------------------------------------------------------------------ parts

def paper_cad():
    """The paper scenario's run "cad": its spec, plant set, nominal set and gains."""
    from rvm1.parameters import load
    from rvm1.scenarios.config import load_scenario
    spec = next(s for s in load_scenario(PAPER).runs if s.name == "cad")
    kp = np.asarray(spec.controller_params["Kp"], dtype=float)
    kd = np.asarray(spec.controller_params["Kd"], dtype=float)
    nominal = spec.controller_model if spec.controller_model not in (None, "plant") else spec.plant_params
    return spec, load(spec.plant_params), load(nominal), kp, kd


def mjcf(robot, step):
    from rvm1.robot_description import to_mjcf
    return to_mjcf(robot, timestep=step, integrator="RK4")


def part_step(rounds: int) -> None:
    from mujoco import rollout

    import mujoco
    from rvm1.scenarios import FMUPlant, fmu_path, run

    spec, robot, nominal, kp, kd = paper_cad()
    n = round(spec.duration / spec.step)
    plant = FMUPlant(fmu_path(spec.fmu))
    first = run(spec, plant)                            # warm-up, and the reference
    if first.status != "ok":
        raise SystemExit(f"bench_peers: rvm1 run failed: {first.message}")
    cols = lambda key: np.column_stack([first.signals[f"{key}[{i}]"] for i in range(1, 6)])
    Q, q_ref, qd_ref = cols("q"), cols("q_ref"), cols("qd_ref")
    q0 = Q[0]
    # every model built here, outside the timed calls
    fast = pd_model(mjcf(robot, spec.step), kp, kd)
    held = pd_model(mjcf(robot, spec.step), kp, kd, held=True)
    gravity = mujoco_gravity(pd_model(mjcf(nominal, spec.step), kp, kd, held=True))
    state0, control = initial_state(fast, q0)[None], pd_controls(q_ref[:n], qd_ref[:n])[None]
    datas = [mujoco.MjData(fast)]
    pin_models = pinocchio_setup(robot, nominal)
    g_check = float(np.abs(gravity(q0) - cols("G")[0]).max())

    def roll():
        states, _ = rollout.rollout(fast, datas, state0, control)
        return np.vstack([q0, states[0, :, 1:6]])

    loops = {"cpu": [], "wall": []}      # rvm1's loop alone: the runner's clocks around it

    def rvm1_run():
        r = run(spec, plant)
        loops["cpu"].append(r.timing["loop_cpu"])
        loops["wall"].append(r.timing.get("native_loop", r.timing["total"] - r.timing["setup"]
                                          - r.timing.get("metrics", 0.0)))
        return r

    sides = {"rvm1": rvm1_run,
             "mj_held": lambda: mujoco_held_loop(held, gravity, q0, q_ref, qd_ref, kp, kd),
             "mj_rollout": roll,
             "pinocchio": lambda: pinocchio_loop(pin_models, robot, q0, q_ref, qd_ref, kp, kd,
                                                 spec.step)}
    m = paired(sides, rounds)
    plant.close()
    res = m["rvm1"]["value"]
    if res.status != "ok":
        raise SystemExit(f"bench_peers: rvm1 run failed: {res.message}")
    loop_cpu, loop_wall = np.array(loops["cpu"]), np.array(loops["wall"])
    us = lambda t: 1e6 * np.asarray(t) / n
    print(f"\n[step] paper run 'cad', {n} communication steps of {spec.step * 1e3:g} ms, "
          f"{rounds} paired rounds; {load_text()}")
    print(f"  (MuJoCo's G(q0) minus rvm1's: {g_check:.1e} N·m)")
    print(f"  {'side':52s} {'CPU us/step':>18s} {'wall us/step':>18s} {'CPU ratio to rvm1':>18s} "
          f"{'wall ratio':>18s} {'max|q-q_rvm1|':>13s}")
    rows = [("rvm1 loop (C, plant FMU through FMI), torque held", loop_cpu, loop_wall, Q),
            ("rvm1 run() whole call (setup + loop + metrics)", m["rvm1"]["cpu"],
             m["rvm1"]["wall"], Q),
            ("MuJoCo RK4 loop in Python, torque held, G nominal", m["mj_held"]["cpu"],
             m["mj_held"]["wall"], m["mj_held"]["value"]),
            ("MuJoCo rollout (PD + G at every RK4 stage)", m["mj_rollout"]["cpu"],
             m["mj_rollout"]["wall"], m["mj_rollout"]["value"]),
            ("Pinocchio RK4 loop in Python, torque held", m["pinocchio"]["cpu"],
             m["pinocchio"]["wall"], m["pinocchio"]["value"])]
    ratios = {}
    for label, cpu, wall, traj in rows:
        cpu, wall = np.asarray(cpu), np.asarray(wall)
        ratios[label] = cpu / loop_cpu
        print(f"  {label:52s} {spread(us(cpu)):>18s} {spread(us(wall)):>18s} "
              f"{spread(cpu / loop_cpu):>18s} {spread(wall / loop_wall):>18s} "
              f"{float(np.abs(traj - Q).max()):13.2g}")
    per_step = float(np.median(us(loop_cpu)))
    print(f"target: rvm1 per step <= 3 us CPU with the FMI calls in the loop: {per_step:.2f} us: "
          f"{verdict(per_step <= 3)}")
    held_ratio = float(np.median(ratios[rows[2][0]]))
    print(f"(no ratio target on the step; MuJoCo held-torque loop / rvm1 loop: {held_ratio:.1f}x, "
          f"rollout / rvm1 loop: {float(np.median(ratios[rows[3][0]])):.1f}x CPU)")
    print("  (the held-torque sides are rvm1's sampled loop and agree with it to rounding; "
          "rollout's per-stage torque differs from it by O(h))")


def _rvm1_command(out):
    exe = Path(sys.executable).with_name("rvm1")
    return [str(exe) if exe.is_file() else shutil.which("rvm1"), "run", str(PAPER), "--quiet",
            "--out", str(out)]


def _process(cmd, cwd):
    def call():
        done = subprocess.run(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True)
        if done.returncode != 0:
            raise SystemExit(f"bench_peers: {' '.join(map(str, cmd))} failed:\n{done.stderr}")
    return call


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.iterdir() if p.is_file())


def part_process(rounds: int) -> None:
    import compileall
    for folder in ("fmu_src", "controllers", "scenarios"):   # as pip does for an install
        compileall.compile_dir(ROOT / folder, quiet=1)
    spec, _robot, _nominal, kp, kd = paper_cad()
    from rvm1.parameters import load
    from rvm1.scenarios import run
    ref = run(spec)      # the reference the MuJoCo script follows (computed outside its time)
    col = lambda key: np.column_stack([ref.signals[f"{key}[{i}]"] for i in range(1, 6)])
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_") as tmp:
        tmp = Path(tmp)
        inputs = tmp / "mujoco_inputs"
        inputs.mkdir()
        for name in ("cad", "solid"):
            (inputs / f"{name}.xml").write_text(mjcf(load(name), spec.step))
        np.savez(inputs / "reference.npz", q_ref=col("q_ref"), qd_ref=col("qd_ref"),
                 step=spec.step, Kp=kp, Kd=kd)
        count = iter(range(10**6))
        script = Path(__file__).with_name("mujoco_paper.py")
        sides = {
            "floor": _process([sys.executable, "-c", "import control, fmpy"], tmp),
            "rvm1": lambda: _process(_rvm1_command(tmp / f"rvm1_{next(count)}"), tmp)(),
            "mujoco": lambda: _process([sys.executable, str(script), str(inputs),
                                        str(tmp / f"mujoco_{next(count)}")], tmp)(),
        }
        paired({k: sides[k] for k in sides}, 1)             # warm-up (disk cache, pyc)
        m = paired(sides, rounds)
        size = lambda prefix: min(_folder_bytes(p) for p in tmp.glob(prefix + "_[0-9]*"))
        sizes = {k: size(k) for k in ("rvm1", "mujoco")}
    cpu = {k: np.asarray(v["cpu"]) for k, v in m.items()}
    wall = {k: np.asarray(v["wall"]) for k, v in m.items()}
    print(f"\n[process] whole processes, {rounds} paired rounds (CPU: the process and every "
          f"child it waited for, the forked drawing worker included); {load_text()}")
    labels = {"floor": 'python -c "import control, fmpy"',
              "rvm1": "rvm1 run scenarios/paper.toml (+ GIF and page)",
              "mujoco": "benchmarks/mujoco_paper.py (MuJoCo)"}
    for k, label in labels.items():
        print(f"  {label:48s} CPU {spread(cpu[k])} s, wall {spread(wall[k])} s")
    ratio, extra = cpu["rvm1"] / cpu["mujoco"], cpu["rvm1"] - cpu["floor"]
    print(f"  rvm1 / MuJoCo: CPU {spread(ratio)}x, wall {spread(wall['rvm1'] / wall['mujoco'])}x;"
          f" rvm1 beyond the floor: CPU {spread(extra)} s, wall "
          f"{spread(wall['rvm1'] - wall['floor'])} s")
    print(f"  files written: rvm1 {sizes['rvm1'] / 1e6:.1f} MB, MuJoCo script "
          f"{sizes['mujoco'] / 1e6:.1f} MB")
    print(f"target: rvm1 CPU <= 1.0x the MuJoCo script's: {np.median(ratio):.2f}x: "
          f"{verdict(np.median(ratio) <= 1.0)}")
    print(f"target: rvm1 CPU <= floor + 0.4 s: floor + {np.median(extra):.2f} s: "
          f"{verdict(np.median(extra) <= 0.4)}")


def _machine_cpu() -> float | None:
    """CPU seconds every process on the machine has used (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as fh:
            user, nice, system, _idle, _iowait, irq, softirq = map(int, fh.readline().split()[1:8])
    except (OSError, ValueError):
        return None
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def _worker_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def part_montecarlo(samples: int, rounds: int, held_samples: int) -> None:
    from mujoco import rollout

    import mujoco
    from distributed import Client

    from rvm1.scenarios.references import reference
    from rvm1.scenarios.sweeps import study as sw
    from rvm1.scenarios.sweeps.backend import RunnerBackend
    from rvm1.scenarios.sweeps.design import expand, load_sweep
    from rvm1.scenarios.sweeps.workers import local_cluster

    sweep = dataclasses.replace(load_sweep(MONTECARLO), samples=samples)
    prepared = [p for p in RunnerBackend().prepare(sweep, expand(sweep)) if p.error is None]
    _spec, robot, nominal, kp, kd = paper_cad()
    base = prepared[0].job[0]
    plants = [p.job[0].plant_params if p.job[1] is not None else robot for p in prepared]
    n = round(base.duration / base.step)
    ref = reference(nominal, base.reference, base.initial, base.final,
                    base.step * np.arange(n + 1), base.start, base.move_time, base.elbow)
    # MuJoCo's models, built before any timing
    t0 = time.perf_counter()
    fast = [pd_model(mjcf(r, base.step), kp, kd) for r in plants]
    held = [pd_model(mjcf(r, base.step), kp, kd, held=True) for r in plants[:held_samples]]
    build = time.perf_counter() - t0
    gravity = mujoco_gravity(pd_model(mjcf(nominal, base.step), kp, kd, held=True))
    control = pd_controls(ref.q[:n], ref.qd[:n])[None]
    state0 = initial_state(fast[0], ref.q_initial)[None]

    def mj_rollout(threads):
        datas = [mujoco.MjData(fast[0]) for _ in range(threads)]
        def call():
            for k in range(0, len(fast), 20):             # bounds the recorded states' memory
                rollout.rollout(fast[k:k + 20], datas, state0, control)
        return call

    def mj_held():
        for model in held:
            mujoco_held_loop(model, gravity, ref.q_initial, ref.q, ref.qd, kp, kd)

    tmp = Path(tempfile.mkdtemp(prefix="rvm1_bench_"))
    count = iter(range(10**6))
    start = {}

    def serial():
        return sw.run_sweep(sweep, tmp / f"serial{next(count)}", workers=0, progress=False,
                            summary=False)

    def dask2():
        c0, t0 = cpu_now(), time.perf_counter()
        cluster = local_cluster(2)
        client = Client(cluster)
        start.setdefault("wall", []).append(time.perf_counter() - t0)
        start.setdefault("cpu", []).append(cpu_now() - c0 + sum(client.run(_worker_cpu).values()))
        try:
            c1, t1 = cpu_now(), time.perf_counter()
            w0 = sum(client.run(_worker_cpu).values())
            res = sw.run_sweep(sweep, tmp / f"dask{next(count)}",
                               scheduler=cluster.scheduler_address, progress=False, summary=False)
            start.setdefault("sweep_wall", []).append(time.perf_counter() - t1)
            start.setdefault("sweep_cpu", []).append(
                cpu_now() - c1 + sum(client.run(_worker_cpu).values()) - w0)
        finally:
            client.close()
            cluster.close()
        return res

    sides = {"serial": serial, "dask": dask2, "mj1": mj_rollout(1), "mj2": mj_rollout(2),
             "mj_held": mj_held}
    m0, c0 = _machine_cpu(), cpu_now()
    w0 = time.perf_counter()
    try:
        m = paired(sides, rounds)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall_all = time.perf_counter() - w0
    # this process's CPU includes the Dask workers', reaped as children when the cluster closed
    other = (None if m0 is None else
             max(0.0, (_machine_cpu() - m0) - (cpu_now() - c0)) / wall_all)
    bad = [r for r in m["serial"]["value"].rows if r["status"] != "ok"]
    scale = len(plants) / max(1, len(held))
    held_cpu = np.asarray(m["mj_held"]["cpu"]) * scale
    held_wall = np.asarray(m["mj_held"]["wall"]) * scale
    serial_cpu, serial_wall = np.asarray(m["serial"]["cpu"]), np.asarray(m["serial"]["wall"])
    dask_wall = np.asarray(start["sweep_wall"])
    print(f"\n[montecarlo] {MONTECARLO.name}: {len(plants)} runnable runs of {samples}, {n} "
          f"steps each, {rounds} paired round(s), {os.cpu_count()} cores; {load_text()}; "
          + ("other load unknown" if other is None else
             f"other processes kept {other:.2f} cores busy on average"))
    print(f"  {'side':56s} {'CPU s':>20s} {'wall s':>20s}")
    rows = [("rvm1 sweep, serial", serial_cpu, serial_wall),
            ("rvm1 sweep, 2 local Dask workers (running cluster)", start["sweep_cpu"], dask_wall),
            ("  the cluster's start (apart)", start["cpu"], start["wall"]),
            ("MuJoCo rollout, 1 thread (per-stage torque, own G)", m["mj1"]["cpu"], m["mj1"]["wall"]),
            ("MuJoCo rollout, 2 threads", m["mj2"]["cpu"], m["mj2"]["wall"]),
            (f"MuJoCo held-torque loop, G nominal ({len(held)} runs x {scale:g})", held_cpu,
             held_wall)]
    for label, cpu, wall in rows:
        print(f"  {label:56s} {spread(cpu):>20s} {spread(wall):>20s}")
    per_run = serial_cpu / len(plants)
    print(f"  rvm1 serial: {1e3 * np.median(per_run):.1f} ms CPU a run, "
          f"{1e6 * np.median(per_run) / n:.2f} us a step, everything included; MuJoCo models "
          f"compiled apart in {build:.2f} s")
    if bad:
        print(f"  note: {len(bad)} rvm1 runs not ok, e.g. {bad[0]['status']}: {bad[0]['message']}")
    fair = held_cpu / serial_cpu
    print(f"target: serial >= 4x faster than MuJoCo with a held torque (CPU): "
          f"{spread(fair)}x: {verdict(np.median(fair) >= 4)}")
    fastpath = np.asarray(m["mj1"]["cpu"]) / serial_cpu
    print(f"  (against MuJoCo's rollout fast path, which does not hold the torque: CPU "
          f"{spread(fastpath)}x, wall {spread(np.asarray(m['mj1']['wall']) / serial_wall)}x)")
    speed = serial_wall / dask_wall
    with_start = serial_wall / (dask_wall + np.asarray(start["wall"]))
    print(f"target: 2 workers >= 1.8x serial (wall, on an idle 2-core machine): {spread(speed)}x"
          f" ({spread(with_start)}x with the cluster's start): {verdict(np.median(speed) >= 1.8)}"
          + ("" if other is None or other < 0.2 else
             f" (not idle: other processes kept {other:.2f} cores busy)"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="step,process,montecarlo")
    parser.add_argument("--rounds", type=int, default=5, help="paired rounds (step, process)")
    parser.add_argument("--mc-rounds", type=int, default=1, help="paired rounds (montecarlo)")
    parser.add_argument("--samples", type=int, default=200, help="Monte Carlo runs")
    parser.add_argument("--held-samples", type=int, default=10,
                        help="Monte Carlo plants the MuJoCo held-torque loop is timed on")
    args = parser.parse_args(argv)
    parts = args.parts.split(",")
    unknown = set(parts) - {"step", "process", "montecarlo"}
    if unknown:
        parser.error(f"--parts: unknown {', '.join(sorted(unknown))} (step, process, montecarlo)")
    try:
        import mujoco
        import pinocchio
    except ImportError:
        raise SystemExit("bench_peers: needs mujoco and pinocchio (pip install -e .[bench])")
    print(f"bench_peers: {describe()}; MuJoCo {mujoco.__version__}, Pinocchio "
          f"{pinocchio.__version__}; {load_text()}")
    if "step" in parts:
        part_step(args.rounds)
    if "process" in parts:
        part_process(args.rounds)
    if "montecarlo" in parts:
        part_montecarlo(args.samples, args.mc_rounds, args.held_samples)
    return 0


if __name__ == "__main__":
    sys.exit(main())
