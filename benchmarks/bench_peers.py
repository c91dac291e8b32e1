"""rvm1 against MuJoCo and Pinocchio on the same work, as ratios measured in one run.

Three comparisons (issue 12's targets printed beside the figures as met / not met):

* ``step`` - cost of one communication step of the paper's closed loop (PD + gravity
  compensation with the paper's gains, G from the plant, 1.5 s at 0.1 ms, run "cad" of
  scenarios/paper.toml): rvm1's runner (whatever path :func:`rvm1.scenarios.run` takes
  for it), MuJoCo ``rollout`` (the PD law as actuators, G as gravity compensation, RK4),
  a MuJoCo RK4 loop with the controller in Python, and a Pinocchio RK4 loop in Python.
  The MuJoCo and Pinocchio models are written from the same parameter set
  (:func:`rvm1.robot_description.to_mjcf` / ``to_urdf``); each loop's trajectory is
  checked against rvm1's.
* ``process`` - the whole ``rvm1 run scenarios/paper.toml`` process (runs, figures, data
  files, summaries) against ``python -c "import control, fmpy"``, the import floor.
* ``montecarlo`` - the 200-run Monte Carlo of scenarios/montecarlo_cad.toml: ``rvm1
  sweep`` serially and on two local Dask workers, against MuJoCo ``rollout`` of the same
  200 perturbed plants on one and two threads.

Times are the best of ``--repeat`` (wall clock, this machine, other load included).
MuJoCo is a benchmark-only dependency: ``pip install -e .[bench]`` (``make bench``).

Usage::

    python benchmarks/bench_peers.py [--parts step,process,montecarlo] [--samples 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import describe

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
MONTECARLO = ROOT / "scenarios" / "montecarlo_cad.toml"


def verdict(ok: bool) -> str:
    return "target met" if ok else "target NOT met"


def best(fn, repeat: int):
    """Smallest wall time [s] of ``repeat`` calls of ``fn`` and the last call's value."""
    times, value = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return min(times), value


# ------------------------------------------------------------------------ peer models

def mujoco_model(robot, step: float, kp=None, kd=None):
    """MuJoCo model of ``robot``: gravity compensated as a passive force (G from the plant).

    With gains ``kp``, ``kd`` [N·m/rad, N·m·s/rad] the PD law is in the model: per joint a
    position actuator (``kp (ctrl - q) - kd qd``, ctrl = q_ref) and a gain-only actuator
    (``kd ctrl``, ctrl = qd_ref), so ``rollout`` runs the closed loop from the reference
    alone; without gains, the file's torque motors (the controller sets ``ctrl = tau``).
    """
    import mujoco

    from rvm1.robot_description import to_mjcf

    spec = mujoco.MjSpec.from_string(to_mjcf(robot, timestep=step, integrator="RK4"))
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    if kp is not None:
        for actuator in list(spec.actuators):
            spec.delete(actuator)
        for j in range(5):
            joint = f"joint{j + 1}"
            pos = spec.add_actuator(name=f"pd{j + 1}", target=joint,
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            pos.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            pos.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            pos.gainprm[0] = kp[j]
            pos.biasprm[:3] = [0.0, -kp[j], -kd[j]]
            ff = spec.add_actuator(name=f"ff{j + 1}", target=joint,
                                   trntype=mujoco.mjtTrn.mjTRN_JOINT)
            ff.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            ff.biastype = mujoco.mjtBias.mjBIAS_NONE
            ff.gainprm[0] = kd[j]
    return spec.compile()


def pd_controls(q_ref, qd_ref):
    """Control rows of :func:`mujoco_model` with gains (actuators pd1, ff1, pd2, ...):
    ``(q_ref_j, qd_ref_j)`` interleaved, shape (K, 10)."""
    u = np.empty((len(q_ref), 10))
    u[:, 0::2], u[:, 1::2] = q_ref, qd_ref
    return u


def mujoco_initial_state(model, q0):
    import mujoco
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return state


def mujoco_python_loop(model, q0, q_ref, qd_ref, kp, kd):
    """The closed loop stepped from Python: ``ctrl = Kp e + Kd ed`` (G: gravity compensation)."""
    import mujoco
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    n = len(q_ref) - 1
    Q = np.empty((n + 1, 5))
    Q[0] = q0
    step, qpos, qvel, ctrl = mujoco.mj_step, data.qpos, data.qvel, data.ctrl
    for k in range(n):
        ctrl[:] = kp * (q_ref[k] - qpos) + kd * (qd_ref[k] - qvel)
        step(model, data)
        Q[k + 1] = qpos
    return Q


def pinocchio_loop(robot, q0, q_ref, qd_ref, kp, kd, h):
    """The closed loop in Python on Pinocchio: G, then RK4 of ABA with the torque held."""
    import pinocchio as pin

    from rvm1.robot_description import to_urdf

    model = pin.buildModelFromXML(to_urdf(robot))
    data = model.createData()
    aba, grav = pin.aba, pin.computeGeneralizedGravity
    b, fc, vc = robot.viscous, robot.coulomb, robot.coulomb_velocity

    def qdd(q, v, tau):
        return aba(model, data, q, v, tau - b * v - fc * np.tanh(v / vc))

    n = len(q_ref) - 1
    Q = np.empty((n + 1, 5))
    q, v = np.array(q0, dtype=float), np.zeros(5)
    Q[0] = q
    for k in range(n):
        tau = kp * (q_ref[k] - q) + kd * (qd_ref[k] - v) + grav(model, data, q)
        a1 = qdd(q, v, tau)
        v2 = v + 0.5 * h * a1
        a2 = qdd(q + 0.5 * h * v, v2, tau)
        v3 = v + 0.5 * h * a2
        a3 = qdd(q + 0.5 * h * v2, v3, tau)
        v4 = v + h * a3
        a4 = qdd(q + h * v3, v4, tau)
        q = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
        v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        Q[k + 1] = q
    return Q


# ------------------------------------------------------------------------------ parts

def paper_cad():
    """The paper scenario's run "cad": its spec, plant set and gains."""
    from rvm1.parameters import load
    from rvm1.scenarios.config import load_scenario
    spec = next(s for s in load_scenario(PAPER).runs if s.name == "cad")
    kp = np.asarray(spec.controller_params["Kp"], dtype=float)
    kd = np.asarray(spec.controller_params["Kd"], dtype=float)
    return spec, load(spec.plant_params), kp, kd


def part_step(repeat: int) -> None:
    from mujoco import rollout

    import mujoco
    from rvm1.scenarios import FMUPlant, fmu_path, run

    spec, robot, kp, kd = paper_cad()
    n = round(spec.duration / spec.step)
    with FMUPlant(fmu_path(spec.fmu)) as plant:
        run(spec, plant)                                  # warm-up (first-call costs)
        t_run, res = best(lambda: run(spec, plant), repeat)
    if res.status != "ok":
        raise SystemExit(f"bench_peers: rvm1 run failed: {res.message}")
    loop = res.timing["total"] - res.timing.get("setup", 0.0) - res.timing.get("metrics", 0.0)
    sig = res.signals
    cols = lambda key: np.column_stack([sig[f"{key}[{i}]"] for i in range(1, 6)])
    Q, q_ref, qd_ref = cols("q"), cols("q_ref"), cols("qd_ref")
    q0 = Q[0]

    pd_model = mujoco_model(robot, spec.step, kp, kd)
    state0 = mujoco_initial_state(pd_model, q0)
    control = pd_controls(q_ref[:n], qd_ref[:n])[None]
    datas = [mujoco.MjData(pd_model)]
    rollout.rollout(pd_model, datas, state0[None], control)
    t_roll, (states, _) = best(lambda: rollout.rollout(pd_model, datas, state0[None], control),
                               repeat)
    Q_roll = np.vstack([q0, states[0, :, 1:6]])
    motor_model = mujoco_model(robot, spec.step)
    t_mjpy, Q_mjpy = best(lambda: mujoco_python_loop(motor_model, q0, q_ref, qd_ref, kp, kd),
                          repeat)
    t_pin, Q_pin = best(lambda: pinocchio_loop(robot, q0, q_ref, qd_ref, kp, kd, spec.step),
                        repeat)

    us = lambda t: 1e6 * t / n
    rows = [("rvm1 run() loop (setup, metrics apart)", loop, Q),
            ("rvm1 run() whole call", t_run, Q),
            ("MuJoCo rollout (PD as actuators)", t_roll, Q_roll),
            ("MuJoCo RK4 loop, controller in Python", t_mjpy, Q_mjpy),
            ("Pinocchio RK4 loop in Python", t_pin, Q_pin)]
    print(f"\n[step] paper run 'cad', {n} communication steps of {spec.step * 1e3:g} ms, "
          f"best of {repeat}")
    print(f"{'loop':42s} {'us/step':>8s} {'rvm1 loop faster by':>20s} {'max |q - q_rvm1| rad':>21s}")
    for label, t, traj in rows:
        dev = float(np.abs(traj - Q).max())
        print(f"{label:42s} {us(t):8.2f} {t / loop:19.2f}x {dev:21.3g}")
    path = getattr(res, "loop", "python")      # which loop the runner took for this run
    if "loop_cpu" in res.timing:
        print(f"{'rvm1 loop, CPU time':42s} {us(res.timing['loop_cpu']):8.2f}")
    limit = 5 if path == "native" else 10
    print(f"target: per step <= {limit} us on the {path} loop (native <= 5, Python-controller "
          f"path <= 10): {us(loop):.2f} us: {verdict(us(loop) <= limit)}")
    print(f"target: >= 2x faster than MuJoCo rollout: {t_roll / loop:.2f}x: "
          f"{verdict(t_roll / loop >= 2)}")
    print("(MuJoCo's actuators recompute the PD torque at each RK4 stage, rvm1 holds it over "
          "the step: hence their trajectories differ by O(h); Pinocchio's loop is rvm1's "
          "sampled loop)")


def _process_cpu(children: bool = False) -> float:
    """CPU seconds (user + system) of this process, or of its finished children."""
    import resource
    usage = resource.getrusage(resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _timed_process(cmd, cwd) -> tuple:
    """Wall time [s] of ``cmd`` and the CPU time [s] of it and its children (user + system)."""
    cpu0, t0 = _process_cpu(children=True), time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    wall, cpu = time.perf_counter() - t0, _process_cpu(children=True) - cpu0
    if done.returncode != 0:
        raise SystemExit(f"bench_peers: {' '.join(map(str, cmd))} failed:\n{done.stderr}")
    return wall, cpu


def _compile_sources() -> None:
    """Byte-compile rvm1's sources, as pip does for an installed package (``make pyc``):
    an editable install under ``PYTHONDONTWRITEBYTECODE`` compiles every module at every
    start otherwise."""
    import compileall
    for folder in ("fmu_src", "controllers", "scenarios"):
        compileall.compile_dir(ROOT / folder, quiet=1)


def part_process(repeat: int) -> None:
    _compile_sources()
    exe = Path(sys.executable).with_name("rvm1")
    rvm1_cmd = [str(exe) if exe.is_file() else shutil.which("rvm1"), "run", str(PAPER),
                "--quiet", "--out"]
    floor_cmd = [sys.executable, "-c", "import control, fmpy"]
    floors, runs = [], []
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_") as tmp:
        _timed_process(floor_cmd, tmp)                    # warm the disk cache
        for k in range(repeat):                           # interleaved: same load for both
            floors.append(_timed_process(floor_cmd, tmp))
            runs.append(_timed_process(rvm1_cmd + [str(Path(tmp) / f"out{k}")], tmp))
        sizes = sorted((p.name, p.stat().st_size) for p in (Path(tmp) / "out0").iterdir())
    (floor, floor_cpu), (whole, whole_cpu) = min(floors), min(runs)
    print(f"\n[process] wall time of the whole process, best of {repeat} (interleaved); CPU "
          "time of that call, its worker processes included")
    floor_label = 'python -c "import control, fmpy"'
    print(f"{floor_label:42s} {floor:7.2f} s  (CPU {floor_cpu:.2f} s)")
    print(f"{'rvm1 run scenarios/paper.toml':42s} {whole:7.2f} s  (floor + {whole - floor:.2f} s, "
          f"{whole / floor:.2f}x the floor; CPU {whole_cpu:.2f} s)")
    print(f"target: <= floor + 0.5 s: {verdict(whole - floor <= 0.5)}")
    print("files: " + ", ".join(f"{name} {size / 1e6:.2f} MB" for name, size in sizes))


def _machine_cpu() -> float | None:
    """CPU seconds every process on the machine has used (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as fh:
            user, nice, system, _idle, _iowait, irq, softirq = map(int, fh.readline().split()[1:8])
    except (OSError, ValueError):
        return None
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


class _OtherLoad:
    """How many cores other processes kept busy while a timing ran (own workers excluded).

    A 2-worker or 2-thread figure on 2 cores means something only when that is near 0.
    """

    def __init__(self, client=None):
        self.client = client

    def _own(self) -> float:
        own = _process_cpu()
        if self.client is not None:
            own += sum(self.client.run(_process_cpu).values())
        return own

    def __enter__(self):
        self.machine, self.own, self.t0 = _machine_cpu(), self._own(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        wall, machine = time.perf_counter() - self.t0, _machine_cpu()
        self.cores = (None if machine is None or self.machine is None else
                      max(0.0, (machine - self.machine) - (self._own() - self.own)) / wall)
        return False

    def __str__(self):
        return ("other load unknown" if self.cores is None else
                f"other processes kept {self.cores:.2f} cores busy")


def part_montecarlo(samples: int) -> None:
    from mujoco import rollout

    import mujoco
    from rvm1.scenarios.sweeps import study as sw
    from rvm1.scenarios.sweeps.backend import RunnerBackend
    from rvm1.scenarios.sweeps.design import expand, load_sweep
    from rvm1.scenarios.sweeps.execute import local_cluster

    sweep = dataclasses.replace(load_sweep(MONTECARLO), samples=samples)
    prepared = RunnerBackend().prepare(sweep, expand(sweep))
    print(f"\n[montecarlo] {MONTECARLO.name}: {samples} runs ({sum(p.error is None for p in prepared)}"
          f" runnable), {os.cpu_count()} cores")
    from distributed import Client

    walls, others = {}, {}
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_") as tmp:
        with _OtherLoad() as others["serial"]:
            res = sw.run_sweep(sweep, Path(tmp) / "serial", workers=0, progress=False,
                               summary=False)
        walls["serial"] = res.wall_time_s
        t0 = time.perf_counter()
        cluster = local_cluster(2)
        startup = time.perf_counter() - t0
        try:
            with Client(cluster) as client, _OtherLoad(client) as others["2 workers"]:
                res2 = sw.run_sweep(sweep, Path(tmp) / "dask",
                                    scheduler=cluster.scheduler_address, progress=False,
                                    summary=False)
        finally:
            cluster.close()
        walls["2 workers"] = res2.wall_time_s
    bad = [r for r in res.rows + res2.rows if r["status"] not in ("ok",)]

    _, robot, kp, kd = paper_cad()
    robots = [p.job[0].plant_params if p.job[1] is not None else robot
              for p in prepared if p.error is None]
    base = prepared[0].job[0]
    t_compile0 = time.perf_counter()
    models = [mujoco_model(r, base.step, kp, kd) for r in robots]
    t_compile = time.perf_counter() - t_compile0
    from rvm1.scenarios.references import reference
    n = round(base.duration / base.step)
    ref = reference(robot, base.reference, base.initial, base.final, base.step * np.arange(n + 1),
                    base.start, base.move_time, base.elbow)
    control = pd_controls(ref.q[:n], ref.qd[:n])[None]
    state0 = mujoco_initial_state(models[0], ref.q_initial)[None]
    mj = {}
    for threads in (1, 2):
        datas = [mujoco.MjData(models[0]) for _ in range(threads)]
        chunk = 20                                      # bounds the recorded states' memory
        with _OtherLoad() as others[threads]:
            t0 = time.perf_counter()
            for k in range(0, len(models), chunk):
                rollout.rollout(models[k:k + chunk], datas, state0, control)
            mj[threads] = time.perf_counter() - t0
    per_run = sum(float(r["wall_time_s"]) for r in res.rows) / len(res.rows)
    print(f"{'rvm1 sweep, serial':42s} {walls['serial']:8.2f} s  ({1e3 * per_run:.1f} ms a run "
          f"with its setup and metrics: {1e6 * per_run / n:.2f} us per step; {others['serial']})")
    print(f"{'rvm1 sweep, 2 local Dask workers':42s} {walls['2 workers']:8.2f} s  "
          f"({walls['serial'] / walls['2 workers']:.2f}x serial on the running cluster; its "
          f"start {startup:.2f} s apart: {walls['2 workers'] + startup:.2f} s, "
          f"{walls['serial'] / (walls['2 workers'] + startup):.2f}x, with it; "
          f"{others['2 workers']})")
    print(f"{'MuJoCo rollout, 1 thread':42s} {mj[1]:8.2f} s  ({others[1]})")
    print(f"{'MuJoCo rollout, 2 threads':42s} {mj[2]:8.2f} s  ({mj[1] / mj[2]:.2f}x 1 thread; "
          f"models compiled in {t_compile:.2f} s, apart; {others[2]})")
    print(f"(the same {len(robots)} plants, {n} RK4 steps of {base.step:g} s each; rvm1's times "
          "include preparing the runs, recording every signal, the metrics and the journal, "
          "MuJoCo's only the rollout. rvm1's controller keeps the nominal cad model, so its "
          "G(q) is computed each step and is not the plant's; MuJoCo's gravity compensation "
          f"is the perturbed plant's own.) Load average now {os.getloadavg()[0]:.2f}")
    if bad:
        print(f"note: {len(bad)} rvm1 runs not ok, e.g. {bad[0]['status']}: {bad[0]['message']}")
    scale = 200 / samples
    print(f"target: <= 15 s serial (200 runs): {walls['serial'] * scale:.1f} s: "
          f"{verdict(walls['serial'] * scale <= 15)}"
          + (f" (scaled from {samples} runs)" if samples != 200 else ""))
    speed = walls["serial"] / walls["2 workers"]
    print(f"target: >= 1.8x with two workers: {speed:.2f}x: {verdict(speed >= 1.8)}")
    for label, ours, theirs in (("serial vs 1 thread", walls["serial"], mj[1]),
                                ("2 workers vs 2 threads", walls["2 workers"], mj[2])):
        print(f"target: >= 3x faster than MuJoCo rollout ({label}): {theirs / ours:.2f}x: "
              f"{verdict(theirs / ours >= 3)}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="step,process,montecarlo")
    parser.add_argument("--repeat", type=int, default=3, help="best of N (step, process)")
    parser.add_argument("--samples", type=int, default=200, help="Monte Carlo runs")
    args = parser.parse_args(argv)
    parts = args.parts.split(",")
    unknown = set(parts) - {"step", "process", "montecarlo"}
    if unknown:
        parser.error(f"--parts: unknown {', '.join(sorted(unknown))} (step, process, montecarlo)")
    try:
        import mujoco
    except ImportError:
        raise SystemExit("bench_peers: needs mujoco (pip install -e .[bench], or make bench)")
    import pinocchio
    print(f"bench_peers: {describe()}; MuJoCo {mujoco.__version__}, Pinocchio "
          f"{pinocchio.__version__}; load average {os.getloadavg()[0]:.1f}")
    if "step" in parts:
        part_step(args.repeat)
    if "process" in parts:
        part_process(args.repeat)
    if "montecarlo" in parts:
        part_montecarlo(args.samples)
    return 0


if __name__ == "__main__":
    sys.exit(main())
