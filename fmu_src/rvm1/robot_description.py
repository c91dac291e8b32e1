"""URDF and MJCF descriptions of any RV-M1 parameter set, for other robotics tools.

Both files carry the same chain as :mod:`rvm1.kinematics`: link i's frame is the
modified-DH frame i of ``docs/model.md`` (joint j placed by ``R_x(alpha_j) T_x(a_j)
T_z(S_j)`` in link j-1, then a revolute joint about its own z), so a reader's joint
vector is rvm1's ``q`` unchanged. Links carry mass, centre of mass and the centroidal
inertia tensor in link-frame axes (tensor entries, ``I_xy = -∫xy dm``, which is what URDF's
``ixy`` and MJCF's ``fullinertia`` hold); a payload is its own point-mass link at the
tool point, welded to the hand (rvm1 merges it into link 5; the readers do the same sum).

What the formats cannot say, said as XML comments in the files:

* joint ranges: the manual's ranges are not mapped to these frames (``docs/model.md``),
  so URDF joints get the wide range ±2π and MJCF joints are unlimited; URDF's required
  ``effort``/``velocity`` are placeholders, not ratings;
* friction: viscous friction is joint damping (exact in both); rvm1's smooth Coulomb term
  ``f_c tanh(qd / v_c)`` has no equivalent: URDF's ``friction`` attribute gets ``f_c``
  (readers that use it apply a dry-friction model of their own), MJCF leaves it out;
* visuals are illustrative cylinders (URDF) or capsules (MJCF) along the link lengths
  a23, a34, S5, p_z, with radius :data:`VISUAL_RADIUS`; they have no mass.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .kinematics import ALPHA
from .number_text import exact
from .parameters import LINK_NAMES, N_JOINTS, Robot

__all__ = ["FORMATS", "VISUAL_RADIUS", "WAIST_COLUMN", "joint_placements", "to_urdf", "to_mjcf", "export",
           "register"]

FORMATS = ("urdf", "mjcf")
_SUFFIX = {"urdf": "urdf", "mjcf": "xml"}
#: Radius of the illustrative link visuals [m].
VISUAL_RADIUS = 0.02
#: Height of the illustrative waist column below the shoulder [m] (not in the parameter set).
WAIST_COLUMN = 0.15
#: URDF joint range [rad] standing for "not enforced" (see the module docstring).
_WIDE = 2 * math.pi


def joint_placements(robot: Robot):
    """Placement of joint j = 1..5 in its parent's frame: twist alpha [rad], xyz [m].

    ``R_x(alpha) T_x(a) T_z(S)`` (paper eq. 2; T_z commutes with the joint's R_z), i.e.
    rotation R_x(alpha) and translation ``R_x(alpha) (a, 0, S)``.
    """
    a = (0.0, 0.0, robot.a23, robot.a34, 0.0)
    S = (0.0, 0.0, 0.0, 0.0, robot.S5)
    out = []
    for j in range(N_JOINTS):
        ca, sa = math.cos(ALPHA[j]), math.sin(ALPHA[j])
        out.append((ALPHA[j], np.array([a[j], -sa * S[j], ca * S[j]])))
    return out


def _segments(robot: Robot):
    """Visual segments per link, (start, end) in the link's own frame [m].

    The waist is a column below the shoulder; each later link spans to the next origin
    (its length along x, or S5 along the wrist's -y = z5), the hand spans p_z along z5.
    """
    return {
        "waist": ((0.0, 0.0, -WAIST_COLUMN), (0.0, 0.0, 0.0)),
        "upper_arm": ((0.0, 0.0, 0.0), (robot.a23, 0.0, 0.0)),
        "forearm": ((0.0, 0.0, 0.0), (robot.a34, 0.0, 0.0)),
        "wrist": ((0.0, 0.0, 0.0), (0.0, -robot.S5, 0.0)),
        "hand": ((0.0, 0.0, 0.0), (0.0, 0.0, robot.p_z)),
    }


def _v(xs) -> str:
    return " ".join(exact(x) for x in xs)


def _tensor(inertia) -> tuple:
    I = np.asarray(inertia)
    return I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]


def _comment(text: str) -> str:
    """Text safe inside an XML comment (which must not hold "--")."""
    return text.replace("--", "- -")


def _header(robot: Robot, fmt: str) -> list[str]:
    return [
        f"<!-- RV-M1 parameter set {robot.name!r} from {_comment(robot.source)}, written by "
        f"rvm1 export-model as {fmt.upper()}. SI units, radians. -->",
        "<!-- Frames: modified Denavit-Hartenberg (Crane & Duffy) as in rvm1's docs/model.md; "
        "joint vector = rvm1's q (phi1, theta2, theta3, theta4, theta5). -->",
        "<!-- Joint ranges: the manual's ranges are not mapped to these frames, so no range "
        "is enforced (URDF: +-2 pi; effort and velocity are placeholders, not ratings). -->",
        "<!-- Friction: viscous -> joint damping; rvm1's smooth Coulomb term "
        "f_c tanh(qd / v_c) has no exact equivalent here. -->",
    ]


def _segment_pose(start, end):
    """Midpoint, length and rotation taking z to the segment direction (rpy / quat)."""
    s, e = np.asarray(start, float), np.asarray(end, float)
    d = e - s
    length = float(np.linalg.norm(d))
    u = d / length
    # rotation about the axis z x u by the angle between z and u
    angle = math.acos(max(-1.0, min(1.0, u[2])))
    axis = np.array([-u[1], u[0], 0.0])
    n = np.linalg.norm(axis)
    axis = axis / n if n > 1e-12 else np.array([1.0, 0.0, 0.0])
    return (s + e) / 2, length, axis, angle


def _rpy_from_axis_angle(axis, angle):
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1 - c
    R = np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                  [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                  [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])
    return (math.atan2(R[2, 1], R[2, 2]), math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0])),
            math.atan2(R[1, 0], R[0, 0]))


def _name_attr(robot: Robot) -> str:
    """The model's name as an XML attribute value, quoted. Imported here: xml.sax.saxutils
    loads urllib and ssl, ~8 ms that every ``rvm1 run`` would pay (the replay imports this
    module for :data:`WAIST_COLUMN`)."""
    from xml.sax.saxutils import quoteattr
    return quoteattr("rvm1_" + robot.name)


def to_urdf(robot: Robot) -> str:
    """URDF text of ``robot`` (links ``base``, the five link names, ``tool``)."""
    lines = ['<?xml version="1.0"?>', *_header(robot, "urdf"),
             f"<robot name={_name_attr(robot)}>",
             '  <link name="base"/>']
    segments = _segments(robot)
    parent = "base"
    for j, ((alpha, xyz), link) in enumerate(zip(joint_placements(robot), robot.links)):
        mid, length, axis, angle = _segment_pose(*segments[link.name])
        ixx, iyy, izz, ixy, ixz, iyz = _tensor(link.inertia)
        lines += [
            f'  <link name="{link.name}">',
            "    <inertial>",
            f'      <origin xyz="{_v(link.com)}" rpy="0 0 0"/>',
            f'      <mass value="{exact(link.mass)}"/>',
            f'      <inertia ixx="{exact(ixx)}" iyy="{exact(iyy)}" izz="{exact(izz)}" '
            f'ixy="{exact(ixy)}" ixz="{exact(ixz)}" iyz="{exact(iyz)}"/>',
            "    </inertial>",
            "    <visual>",
            f'      <origin xyz="{_v(mid)}" rpy="{_v(_rpy_from_axis_angle(axis, angle))}"/>',
            f'      <geometry><cylinder radius="{exact(VISUAL_RADIUS)}" length="{exact(length)}"/>'
            "</geometry>",
            "    </visual>",
            "  </link>",
            f'  <joint name="joint{j + 1}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{link.name}"/>',
            f'    <origin xyz="{_v(xyz)}" rpy="{exact(alpha)} 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{exact(-_WIDE)}" upper="{exact(_WIDE)}" effort="1e6" velocity="1e6"/>',
            f'    <dynamics damping="{exact(robot.viscous[j])}" friction="{exact(robot.coulomb[j])}"/>',
            "  </joint>",
        ]
        parent = link.name
    lines += ['  <link name="tool"/>',
              '  <joint name="tool_mount" type="fixed">',
              '    <parent link="hand"/>', '    <child link="tool"/>',
              f'    <origin xyz="0 0 {exact(robot.p_z)}" rpy="0 0 0"/>',
              "  </joint>"]
    if robot.payload > 0:
        lines += ["  <!-- payload: a point mass at the tool point -->",
                  '  <link name="payload">', "    <inertial>",
                  '      <origin xyz="0 0 0" rpy="0 0 0"/>',
                  f'      <mass value="{exact(robot.payload)}"/>',
                  '      <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>',
                  "    </inertial>", "  </link>",
                  '  <joint name="payload_mount" type="fixed">',
                  '    <parent link="tool"/>', '    <child link="payload"/>',
                  '    <origin xyz="0 0 0" rpy="0 0 0"/>', "  </joint>"]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def _quat_x(alpha):
    return (math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0)


def to_mjcf(robot: Robot, timestep: float = 1e-4, integrator: str = "RK4") -> str:
    """MJCF (MuJoCo) text of ``robot``: nested bodies, hinge joints, a ``tool`` site.

    Parameters
    ----------
    robot : Robot
    timestep : float
        ``option timestep`` [s] (rvm1's communication step by default).
    integrator : str
        ``option integrator`` (rvm1 integrates with RK4).
    """
    g = robot.gravity
    lines = [*_header(robot, "mjcf"),
             f"<mujoco model={_name_attr(robot)}>",
             '  <compiler angle="radian" inertiafromgeom="false" autolimits="false"/>',
             f'  <option timestep="{exact(timestep)}" integrator="{integrator}" gravity="{_v(g)}"/>',
             "  <!-- visual geoms only: no contacts, no mass (inertiafromgeom=false) -->",
             '  <default><geom contype="0" conaffinity="0" rgba="0.9 0.5 0.1 1"/></default>',
             "  <worldbody>"]
    segments = _segments(robot)
    indent = "    "
    for j, ((alpha, xyz), link) in enumerate(zip(joint_placements(robot), robot.links)):
        ixx, iyy, izz, ixy, ixz, iyz = _tensor(link.inertia)
        start, end = segments[link.name]
        lines += [
            f'{indent}<body name="{link.name}" pos="{_v(xyz)}" quat="{_v(_quat_x(alpha))}">',
            f'{indent}  <joint name="joint{j + 1}" type="hinge" axis="0 0 1" limited="false" '
            f'damping="{exact(robot.viscous[j])}"/>',
            f'{indent}  <inertial pos="{_v(link.com)}" mass="{exact(link.mass)}" '
            f'fullinertia="{_v((ixx, iyy, izz, ixy, ixz, iyz))}"/>',
            f'{indent}  <geom type="capsule" fromto="{_v(start)} {_v(end)}" '
            f'size="{exact(VISUAL_RADIUS)}"/>',
        ]
        indent += "  "
    lines.append(f'{indent}<site name="tool" pos="0 0 {exact(robot.p_z)}" size="0.005"/>')
    if robot.payload > 0:
        lines += [f"{indent}<!-- payload: a point mass at the tool point -->",
                  f'{indent}<body name="payload" pos="0 0 {exact(robot.p_z)}">',
                  f'{indent}  <inertial pos="0 0 0" mass="{exact(robot.payload)}" '
                  'diaginertia="0 0 0"/>',
                  f"{indent}</body>"]
    for _ in LINK_NAMES:
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["  </worldbody>",
              "  <actuator>"]
    lines += [f'    <motor name="tau{j + 1}" joint="joint{j + 1}" gear="1" ctrllimited="false"/>'
              for j in range(N_JOINTS)]
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines) + "\n"


def export(robot: Robot, fmt: str) -> str:
    """The description of ``robot`` in format ``fmt`` (``urdf`` or ``mjcf``)."""
    if fmt == "urdf":
        return to_urdf(robot)
    if fmt == "mjcf":
        return to_mjcf(robot)
    raise ValueError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")


def _cmd_export(args):
    from .atomic import write_text_atomic
    from .verbs import check_out_file, load_robot
    robot = load_robot(args.params)         # a bad set: its message, exit 2
    text = export(robot, args.format)
    if args.out in (None, "-"):
        print(text, end="")
        return 0
    out = Path(args.out)
    check_out_file(out, example=f"rvm1_{robot.name}.{_SUFFIX[args.format]}")
    write_text_atomic(out, text)             # a full disk: rvm1.cli.main says so, exit 1
    print(f"wrote {out} ({args.format.upper()}, set {robot.name})")
    return 0


def register(sub):
    """The ``export-model`` subcommand."""
    from rvm1.verbs import add_verb
    p = add_verb(sub, "export-model")
    p.add_argument("--params", default="cad",
                   help="parameter set: a shipped name (cad, solid) or a TOML file")
    p.add_argument("--format", choices=FORMATS, default="urdf",
                   help="urdf (Pinocchio, ROS) or mjcf (MuJoCo); default urdf")
    p.add_argument("--out", help="output file (default: standard output)")
    p.set_defaults(func=_cmd_export)
