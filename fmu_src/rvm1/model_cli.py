"""The model verbs ``rvm1 fk``, ``ik`` and ``dynamics``: degrees at the command line, radians inside."""

from __future__ import annotations

import argparse
import json

from .verbs import UsageError, add_verb, deg_vector, finite, load_robot


def _print(obj, as_json):
    if as_json:
        print(json.dumps(obj, indent=2))
        return
    for key, value in obj.items():
        if isinstance(value, list) and value and isinstance(value[0], list):
            print(f"{key}:")
            for row in value:
                print("  " + "  ".join(f"{x:12.6g}" for x in row))
        elif isinstance(value, list):
            print(f"{key}: " + "  ".join(f"{x:.6g}" for x in value))
        else:
            print(f"{key}: {value}")


def _cmd_fk(args):
    import numpy as np
    from .kinematics import frames, rpy_from_rotation
    robot = load_robot(args.params)
    q = deg_vector(args.q, "q")
    fr = frames(robot, q)
    out = {"params": robot.name, "q_deg": list(np.degrees(q)),
           "tool_position_m": list(fr.tool[:3, 3]),
           "tool_rpy_deg": list(np.degrees(rpy_from_rotation(fr.tool[:3, :3]))),
           "tool_pose": fr.tool.tolist()}
    if args.frames:
        out["frame_origins_m"] = fr.o.tolist()
        out["com_positions_m"] = fr.com.tolist()
    _print(out, args.json)
    return 0


def _cmd_ik(args):
    import numpy as np
    from .kinematics import UnreachableError, inverse_all, pose
    robot = load_robot(args.params)
    target = pose(finite(args.position, "position", "m"),
                  np.radians(finite(args.rpy, "rpy", "degrees")))
    try:
        solutions = inverse_all(robot, target, project=args.project)
    except UnreachableError as exc:
        raise UsageError(f"unreachable: {exc}") from None
    branches = ["up", "down"] if args.elbow == "both" else [args.elbow]
    out = {"params": robot.name}
    for branch in branches:
        out[f"q_elbow_{branch}_deg"] = list(np.degrees(solutions[branch]))
    _print(out, args.json)
    return 0


def _cmd_dynamics(args):
    import numpy as np
    from . import dynamics as dyn
    robot = load_robot(args.params)
    q = deg_vector(args.q, "q")
    qd = deg_vector(args.qd, "qd", "deg/s")
    qdd = deg_vector(args.qdd, "qdd", "deg/s²")
    out = {"params": robot.name, "q_deg": list(np.degrees(q)),
           "M_kg_m2": dyn.mass_matrix(robot, q).tolist(),
           "C_kg_m2_per_s": dyn.coriolis_matrix(robot, q, qd).tolist(),
           "G_N_m": list(dyn.gravity(robot, q)),
           "tau_N_m": list(dyn.inverse_dynamics(robot, q, qd, qdd))}
    _print(out, args.json)
    return 0


def register(sub):
    """The model commands: fk, ik, dynamics."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--params", default="cad",
                        help="parameter set: a shipped name (cad, solid) or a TOML file "
                        "(default cad)")
    common.add_argument("--json", action="store_true",
                        help="print JSON instead of text (SI units, angles in degrees)")

    p = add_verb(sub, "fk", parents=[common])
    p.add_argument("--q", nargs=5, type=float, required=True, metavar="DEG",
                   help="joint angles phi1 theta2 theta3 theta4 theta5 [deg]")
    p.add_argument("--frames", action="store_true", help="also print every link frame")
    p.set_defaults(func=_cmd_fk)

    p = add_verb(sub, "ik", parents=[common])
    p.add_argument("--position", nargs=3, type=float, required=True, metavar="M",
                   help="tool point x y z [m]")
    p.add_argument("--rpy", nargs=3, type=float, default=[180.0, 0.0, 0.0], metavar="DEG",
                   help="roll pitch yaw [deg] (default 180 0 0: tool pointing down)")
    p.add_argument("--elbow", choices=["up", "down", "both"], default="both",
                   help="elbow branch of the solution (default both)")
    p.add_argument("--project", action="store_true",
                   help="project an orientation a 5-axis arm cannot take onto the nearest one")
    p.set_defaults(func=_cmd_ik)

    p = add_verb(sub, "dynamics", parents=[common])
    p.add_argument("--q", nargs=5, type=float, default=[0.0] * 5, metavar="DEG",
                   help="joint angles [deg] (default 0 0 0 0 0)")
    p.add_argument("--qd", nargs=5, type=float, default=[0.0] * 5, metavar="DEG/S",
                   help="joint velocities [deg/s] (default 0)")
    p.add_argument("--qdd", nargs=5, type=float, default=[0.0] * 5, metavar="DEG/S2",
                   help="joint accelerations [deg/s²] for tau (default 0)")
    p.set_defaults(func=_cmd_dynamics)
