"""The paper scenario's two runs in MuJoCo, as a MuJoCo user would write them: the peer of
``rvm1 run scenarios/paper.toml`` in ``bench_peers.py --parts process``.

Per run (``cad``, ``solid``): the exported MJCF (``rvm1 export-model --format mjcf``) with
the PD law as actuators and gravity compensation, one ``rollout`` of 1.5 s at 0.1 ms (RK4),
then a CSV (one sample per millisecond, 17 significant digits), a full-rate ``.npz`` and,
for both runs, four figures of the same layout as rvm1's (joint angles, joint errors of all
joints and of joints 2-4, tool error). It writes fewer signals than rvm1 (no G, rpy,
qdd_ref columns, and no GIF or page).

Usage::

    python benchmarks/mujoco_paper.py INPUT_DIR OUT_DIR

``INPUT_DIR`` holds ``cad.xml``, ``solid.xml`` and ``reference.npz`` (``q_ref``,
``qd_ref`` of shape (K, 5) at the communication times, ``step``, ``Kp``, ``Kd``), which
``bench_peers.py`` writes before it times anything.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def pd_model(mjcf: str, kp, kd, held: bool = False):
    """MuJoCo model of an exported MJCF with the controller inside.

    ``held=False``: MuJoCo's fast path: per joint a position actuator (``kp (ctrl - q) -
    kd qd``, ctrl = q_ref) and a gain-only one (``kd ctrl``, ctrl = qd_ref), gravity
    compensated on every body and routed through the actuators (so the joint actuator
    force is the torque, PD + G); MuJoCo evaluates both at every RK4 stage, not once per
    step. ``held=True``: the file's torque motors and no compensation (the controller
    sets ``ctrl = tau`` once per step, held over it, as rvm1 does).
    """
    import mujoco

    spec = mujoco.MjSpec.from_string(mjcf)
    if held:
        return spec.compile()
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for joint in spec.joints:
        joint.actgravcomp = True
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
        spec.add_sensor(name=f"tau{j + 1}", type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=joint)
    spec.add_sensor(name="tool", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="tool")
    return spec.compile()


def pd_controls(q_ref, qd_ref):
    """Control rows of :func:`pd_model`'s actuators (pd1, ff1, pd2, ...): ``(q_ref_j,
    qd_ref_j)`` interleaved, shape (K, 10)."""
    u = np.empty((len(q_ref), 10))
    u[:, 0::2], u[:, 1::2] = q_ref, qd_ref
    return u


def initial_state(model, q0):
    """MuJoCo's full physics state of ``model`` at rest in ``q0``."""
    import mujoco
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return state


def tool_points(model, Q):
    """Tool site position [m] at each row of ``Q`` (forward kinematics), shape (len(Q), 3)."""
    import mujoco
    data, site = mujoco.MjData(model), model.site("tool").id
    P = np.empty((len(Q), 3))
    for k, q in enumerate(Q):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        P[k] = data.site_xpos[site]
    return P


def simulate(model, q_ref, qd_ref) -> dict:
    """The closed loop of ``model`` (:func:`pd_model`) from rest at ``q_ref[0]``:
    ``{signal: (K, m) array}`` at the communication times."""
    from mujoco import rollout

    import mujoco
    n = len(q_ref) - 1
    state, sensors = rollout.rollout(model, mujoco.MjData(model),
                                     initial_state(model, q_ref[0])[None],
                                     pd_controls(q_ref[:n], qd_ref[:n])[None])
    q = np.vstack([q_ref[0], state[0, :, 1:6]])
    qd = np.vstack([np.zeros(5), state[0, :, 6:11]])
    tau = np.vstack([sensors[0, :1, :5], sensors[0, :, :5]])  # sample 0: the first step's
    p = np.vstack([tool_points(model, q_ref[:1]), sensors[0, :, 5:8]])
    return {"q_ref": q_ref, "qd_ref": qd_ref, "q": q, "qd": qd, "e": q_ref - q,
            "tau": tau, "p": p, "e_p": tool_points(model, q_ref) - p}


def write_files(name, time, signals, out: Path, every: int) -> None:
    columns = {"time": time}
    for key, values in signals.items():
        columns.update({f"{key}[{i + 1}]": values[:, i] for i in range(values.shape[1])})
    np.savez(out / f"{name}.npz", **columns)
    rows = np.r_[np.arange(0, len(time), every), len(time) - 1]
    np.savetxt(out / f"{name}.csv", np.column_stack(list(columns.values()))[rows],
               delimiter=",", fmt="%.17g", header=",".join(columns), comments="")


def figures(time, runs: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = 180 / np.pi
    layouts = [("fig10_joint_angles.png", "q", range(5), deg, True),
               ("fig12_joint_errors_all.png", "e", range(5), deg, False),
               ("fig12_joint_errors_234.png", "e", (1, 2, 3), deg, False),
               ("fig13_tool_error.png", "e_p", range(3), 1e3, False)]
    for file, key, index, scale, reference in layouts:
        fig, axes = plt.subplots(len(index), 1, sharex=True, figsize=(8, 2.2 * len(index) + 1),
                                 dpi=110)
        for ax, i in zip(axes, index):
            if reference:
                ax.plot(time, runs["cad"]["q_ref"][:, i] * scale, "k--", lw=1, label="reference")
            for name, signals in runs.items():
                ax.plot(time, signals[key][:, i] * scale, lw=1.2, label=name)
            ax.set_ylabel(f"{key}[{i + 1}]")
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("time [s]")
        fig.savefig(out / file)
        plt.close(fig)


def main(argv) -> int:
    source, out = Path(argv[0]), Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    ref = np.load(source / "reference.npz")
    q_ref, qd_ref, step = ref["q_ref"], ref["qd_ref"], float(ref["step"])
    time = step * np.arange(len(q_ref))
    runs = {}
    for name in ("cad", "solid"):
        model = pd_model((source / f"{name}.xml").read_text(), ref["Kp"], ref["Kd"])
        runs[name] = simulate(model, q_ref, qd_ref)
        write_files(name, time, runs[name], out, max(1, round(1e-3 / step)))
    figures(time, runs, out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
