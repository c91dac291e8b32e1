"""The ``rvm1`` command line. Angles are read and printed in degrees; radians inside.

Each feature module contributes its subcommands through ``register(subparsers)``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

import numpy as np

from . import __version__

#: Modules that add subcommands (each has ``register(subparsers)``).
_COMMAND_MODULES = ["rvm1.cli", "rvm1.fmu_build", "rvm1.robot_description",
                    "rvm1.scenarios.cli", "rvm1.scenarios.replay", "rvm1.scenarios.sweep"]


def _deg_vector(values, name):
    if len(values) != 5:
        raise SystemExit(f"rvm1: --{name} expects 5 values (degrees), got {len(values)}")
    return np.radians(np.array(values, dtype=float))


def _load_robot(params):
    from .parameters import ParameterError, load
    try:
        return load(params)
    except ParameterError as exc:
        raise SystemExit(f"rvm1: {exc}") from None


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
    from .kinematics import frames, rpy_from_rotation
    robot = _load_robot(args.params)
    q = _deg_vector(args.q, "q")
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
    from .kinematics import UnreachableError, inverse_all, pose
    robot = _load_robot(args.params)
    target = pose(np.array(args.position, dtype=float), np.radians(args.rpy))
    try:
        solutions = inverse_all(robot, target, project=args.project)
    except UnreachableError as exc:
        print(f"rvm1 ik: unreachable: {exc}", file=sys.stderr)
        return 2
    branches = ["up", "down"] if args.elbow == "both" else [args.elbow]
    out = {"params": robot.name}
    for branch in branches:
        out[f"q_elbow_{branch}_deg"] = list(np.degrees(solutions[branch]))
    _print(out, args.json)
    return 0


def _cmd_dynamics(args):
    from . import dynamics as dyn
    robot = _load_robot(args.params)
    q = _deg_vector(args.q, "q")
    qd = _deg_vector(args.qd, "qd")
    qdd = _deg_vector(args.qdd, "qdd")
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
                        help="parameter set: a shipped name (cad, solid) or a TOML file")
    common.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("fk", parents=[common], help="forward kinematics at joint angles")
    p.add_argument("--q", nargs=5, type=float, required=True, metavar="DEG",
                   help="joint angles phi1 theta2 theta3 theta4 theta5 [deg]")
    p.add_argument("--frames", action="store_true", help="also print every link frame")
    p.set_defaults(func=_cmd_fk)

    p = sub.add_parser("ik", parents=[common], help="closed-form inverse kinematics")
    p.add_argument("--position", nargs=3, type=float, required=True, metavar="M",
                   help="tool point x y z [m]")
    p.add_argument("--rpy", nargs=3, type=float, default=[180.0, 0.0, 0.0], metavar="DEG",
                   help="roll pitch yaw [deg] (default 180 0 0: tool pointing down)")
    p.add_argument("--elbow", choices=["up", "down", "both"], default="both")
    p.add_argument("--project", action="store_true",
                   help="project an orientation a 5-axis arm cannot take onto the nearest one")
    p.set_defaults(func=_cmd_ik)

    p = sub.add_parser("dynamics", parents=[common], help="M, C, G and tau at a state")
    p.add_argument("--q", nargs=5, type=float, default=[0.0] * 5, metavar="DEG")
    p.add_argument("--qd", nargs=5, type=float, default=[0.0] * 5, metavar="DEG/S")
    p.add_argument("--qdd", nargs=5, type=float, default=[0.0] * 5, metavar="DEG/S2")
    p.set_defaults(func=_cmd_dynamics)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rvm1", description="RV-M1 model, plant FMUs and co-simulation scenarios")
    parser.add_argument("--version", action="version", version=f"rvm1 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in _COMMAND_MODULES:
        module = sys.modules[__name__] if name == __name__ else importlib.import_module(name)
        module.register(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
