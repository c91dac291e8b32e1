"""``rvm1 excite`` (an excitation scenario) and ``rvm1 identify DATA`` (a parameter set).

The commands' output files are written atomically (temporary file, then rename).
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

# The identification's linear algebra is small (a few thousand rows by 39 to 60 columns):
# OpenBLAS's threads cost more than they give, 25x on a loaded 2-core machine (a 200 x 60 QR:
# 0.5 ms on one thread, 12 ms on two). Set before numpy loads, i.e. when the verb runs
# from the command line; a caller that imported numpy first keeps its own setting.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from .number_text import exact
from .atomic import write_text_atomic
from .identification_report import identification_report, term_lines, verdict

__all__ = ["register", "excite_scenario_text", "identified_toml"]

#: Default excitation limits [deg, deg/s, deg/s²] about the paper's initial pose.
DEFAULT_CENTRE_DEG = (0.0, 69.0, -72.0, 3.0, 0.0)
DEFAULT_RANGE_DEG = (60.0, 25.0, 30.0, 45.0, 90.0)
DEFAULT_QD_DEG = (90.0,) * 5
DEFAULT_QDD_DEG = (450.0,) * 5


def _list(values):
    return "[" + ", ".join(exact(v) for v in values) + "]"


def _short(values):
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def excite_scenario_text(traj, cond: float, params: str = "cad", periods: int = 2,
                         start: float = 0.5, step: float = 1e-4, limits=None) -> str:
    """A scenario file that runs ``traj`` (a FourierTrajectory) on the plant FMU."""
    duration = start + periods * traj.period
    duration = round(duration / step) * step
    lines = [
        "# Excitation trajectory for identification, written by `rvm1 excite`: a finite",
        "# Fourier series per joint (rvm1.excitation), starting and ending at rest.",
        f"# Condition number of the column-normalised base regressor over a period: {cond:.4g}",
    ]
    if limits is not None:
        lines += [f"# limits: centre {_short(np.degrees(limits.centre))} deg, half range "
                  f"{_short(np.degrees(limits.half_range))} deg,",
                  f"#   |qd| <= {_short(np.degrees(limits.qd_max))} deg/s, "
                  f"|qdd| <= {_short(np.degrees(limits.qdd_max))} deg/s²"]
    lines += [
        "# Run it: rvm1 run excite.toml --out results/excite (CSV of q, qd, tau per run).",
        f'title = "Excitation for identification, {periods} periods of {traj.period:g} s"',
        'fmu = "native"',
        f'plant_params = "{params}"',
        'controller = "computed_torque"',
        'controller_model = "plant"',
        'reference = "fourier"',
        f"start = {start!r}",
        f"duration = {duration!r}",
        f"step = {step!r}",
        "",
        "[fourier]",
        f"frequency = {traj.frequency!r}        # base frequency [Hz]",
        f"offset = {_list(traj.offset)}   # [rad]",
        "a = [" + ", ".join(_list(r) for r in traj.a) + "]   # [rad/s]",
        "b = [" + ", ".join(_list(r) for r in traj.b) + "]   # [rad/s]",
        "",
    ]
    return "\n".join(lines)


def identified_toml(result) -> str:
    """TOML text of an :class:`~rvm1.identification.Identification`, rvm1's parameter format.

    Each link value carries provenance ``identified`` and a note with its standard
    deviation; values the torques do not determine say they follow the prior. The base
    parameters, their regrouping and their WLS estimates are appended as comments.
    """
    from .identification import value_uncertainty
    from .parameters import to_toml
    from .regressor import PARAMETER_NAMES, PARAMETER_UNITS

    sd_values, from_prior = value_uncertainty(result)
    notes = {}
    for key, sd in sd_values.items():
        prior = from_prior[key]
        text = sd if isinstance(sd, str) else f"{sd:.3g}"
        notes[key] = (f"follows the prior {result.settings['prior']}: torques do not determine it "
                      "(only base-parameter combinations)" if prior else f"sd {text} (1 sigma)")
    for kind, offset in (("viscous", 50), ("coulomb", 55)):
        sds = result.sd[offset:offset + 5]
        notes[f"friction.{kind}"] = "sd " + ", ".join(f"{s:.3g}" for s in sds) + " (1 sigma)"
    text = to_toml(result.robot, notes=notes)
    w = result.estimate
    lines = ["", "# ---- identification record (rvm1 identify) ----",
             f"# samples {result.n_samples}; condition number {result.condition_number:.4g}; "
             f"filter {result.settings}",
             "# torque residual RMS per joint [N·m]: "
             + ", ".join(f"{x:.4g}" for x in w.residual_rms),
             f"# base parameters ({w.method.upper()} estimate ± 1 sigma), pi_base = K pi:"]
    for k, formula in enumerate(result.base.formulas()):
        unit = PARAMETER_UNITS[PARAMETER_NAMES.index(result.base.names[k])]
        lines.append(f"#   {formula}  =  {w.value[k]:.6g} ± {w.sd[k]:.2g} {unit}")
    lines += term_lines(result, "#   ")
    return text + "\n".join(lines) + "\n"


#: Most harmonics ``rvm1 excite`` optimises: the optimiser's grid (120 samples a period)
#: resolves far more, but its cost grows with the square of the coefficients, and harmonics
#: this high are cut by the acceleration limit anyway.
MAX_HARMONICS = 20
#: Most periods written into the scenario.
MAX_PERIODS = 1000


def _cmd_excite(args) -> int:
    from .verbs import UsageError, check_out_file, deg_vector, finite, load_robot
    from .excitation import Limits, optimise
    from .identification import MAX_CONDITION

    if not 2 <= args.harmonics <= MAX_HARMONICS:
        raise UsageError(f"--harmonics: expected a whole number from 2 to {MAX_HARMONICS}, "
                         f"got {args.harmonics}")
    frequency = float(finite([args.frequency], "frequency", "Hz")[0])
    if not frequency > 0:
        raise UsageError(f"--frequency: expected a number > 0 [Hz], got {args.frequency!r}")
    if not 1 <= args.periods <= MAX_PERIODS:
        raise UsageError(f"--periods: expected a whole number from 1 to {MAX_PERIODS}, "
                         f"got {args.periods}")
    if args.maxiter < 1:
        raise UsageError(f"--maxiter: expected a whole number >= 1, got {args.maxiter}")
    robot = load_robot(args.params)
    limits = Limits(*(deg_vector(getattr(args, name), name.replace("_", "-"), unit)
                      for name, unit in (("centre_deg", "degrees"), ("range_deg", "degrees"),
                                         ("qd_max_deg", "deg/s"), ("qdd_max_deg", "deg/s²"))))
    for name, option in (("half_range", "range-deg"), ("qd_max", "qd-max-deg"),
                         ("qdd_max", "qdd-max-deg")):
        if not np.all(getattr(limits, name) > 0):
            raise UsageError(f"--{option}: every limit must be > 0, got "
                             f"{' '.join(f'{v:g}' for v in getattr(args, option.replace('-', '_')))}")
    check_out_file(args.out, example="excite.toml")
    print(f"optimising {args.harmonics} harmonics of {frequency:g} Hz ...", file=sys.stderr)
    with warnings.catch_warnings():
        # limits too tight for any excitation: scipy's finite differences of an infinite
        # condition number warn; the verdict below says what went wrong
        warnings.simplefilter("ignore", RuntimeWarning)
        traj, cond = optimise(robot, limits, frequency, args.harmonics, maxiter=args.maxiter,
                              seed=args.seed)
    if not cond <= MAX_CONDITION:
        print(f"rvm1 excite: no usable excitation found: condition number {cond:.4g} (rvm1 "
              f"identify refuses above {MAX_CONDITION:g}); {args.out} not written. Widen the "
              "limits, add harmonics or iterations (--maxiter), or try another --seed",
              file=sys.stderr)
        return 1
    write_text_atomic(args.out, excite_scenario_text(traj, cond, args.params, args.periods,
                                                limits=limits))
    print(f"wrote {args.out}: condition number {cond:.4g}, period {traj.period:g} s, "
          f"{args.periods} periods")
    return 0


def _cmd_identify(args) -> int:
    from .verbs import UsageError, check_out_file
    from .identification import identify
    from .identification_data import DataError
    from .identification_read import read_data, run_step
    from .parameters import ParameterError, load, loads

    import math
    auto = {}
    for option, text, unit in (("--window", args.window, "a duration > 0 [s]"),
                               ("--cutoff", args.cutoff, "a frequency > 0 [Hz]")):
        auto[option] = None
        if text != "auto":
            try:
                auto[option] = float(text)
            except ValueError:
                raise UsageError(f"{option}: expected auto or {unit}, got {text!r}") from None
            if not (math.isfinite(auto[option]) and auto[option] > 0):
                raise UsageError(f"{option}: expected auto or {unit}, got {auto[option]!r}")
    window = auto["--window"]
    hold = args.torque_held
    if hold is not True and hold is not None and not (math.isfinite(hold) and hold >= 0):
        raise UsageError(f"--torque-held: expected a hold time >= 0 [s] (0: measured, not "
                         f"held) or nothing (one sample interval), got {hold!r}")
    if args.max_error is not None and not (math.isfinite(args.max_error) and args.max_error > 0):
        raise UsageError(f"--max-error: expected a percentage > 0, got {args.max_error!r}")
    max_error = None if args.max_error is None else args.max_error / 100
    for option, value, ok, want in (
            ("--polyorder", args.polyorder, lambda v: 1 <= v <= 10, "a whole number from 1 to 10"),
            ("--max-condition", args.max_condition, lambda v: v >= 1, "a number >= 1"),
            ("--prior-weight", args.prior_weight, lambda v: math.isfinite(v) and v > 0,
             "a number > 0"),
            ("--holdout", args.holdout, lambda v: 0 <= v <= 0.5, "a share from 0 to 0.5")):
        if not ok(value):
            raise UsageError(f"{option}: expected {want}, got {value!r}")
    if args.coulomb_velocity is not None and not (math.isfinite(args.coulomb_velocity)
                                                  and args.coulomb_velocity > 0):
        raise UsageError(f"--coulomb-velocity: expected a velocity > 0 [rad/s], got "
                         f"{args.coulomb_velocity!r}")
    check_out_file(args.out, example="my_arm.toml")
    check_out_file(Path(args.out).with_suffix(".report.md"), "--out (its report)")
    from .identification_terms import Terms
    if args.payload and (args.closed_loop or args.rotor_inertia or args.torque_offset):
        raise UsageError("--payload fits the payload on the known arm alone: it does not take "
                         "--closed-loop, --rotor-inertia or --torque-offset")
    try:
        terms = Terms(tuple(args.rotor_inertia or ()), tuple(args.torque_offset or ()))
    except ValueError as exc:
        raise UsageError(f"--rotor-inertia / --torque-offset: {str(exc).split(': ', 1)[1]}") \
            from None
    try:
        prior = load(args.prior)
        data = read_data(args.data, resample=args.resample)
        print(f"{args.data}: {len(data.t)} samples at {1 / data.dt:.6g} Hz; columns "
              f"{data.columns}", file=sys.stderr)
        hold_from = ""
        if hold is None:            # not given: the run's own step, if rvm1 ran it
            found = run_step(args.data)
            hold, hold_from = (0.0, "") if found is None else (found[0], f" ({found[1]})")
            if found is not None:
                print(f"torque held {hold:.6g} s: {found[1]} (--torque-held overrides)",
                      file=sys.stderr)
        if args.payload:
            return _identify_payload(args, data, prior, window, hold, auto["--cutoff"])
        result = identify(data, prior, window=window, polyorder=args.polyorder,
                          torque_hold=hold, max_condition=args.max_condition,
                          cutoff=auto["--cutoff"], terms=terms,
                          prior_weight=args.prior_weight, coulomb_velocity=args.coulomb_velocity,
                          name=args.name or Path(args.out).stem, checks=not args.skip_checks,
                          holdout=args.holdout, closed_loop=args.closed_loop)
        text = identified_toml(result)
        load_check = loads(text, str(args.out))      # the file must load as it will be read
    except (DataError, ParameterError) as exc:
        raise UsageError(str(exc)) from None
    v = result.validation
    report = identification_report(result, data, max_error, hold_from)
    if "held-out" in v["overall"]:
        o = v["overall"]["held-out"]
        noise = "" if v["noise floor"] is None else \
            f"; an exact set on data this noisy: about {100 * v['noise floor']:.3g} %"
        print(f"held-out torque error over all joints {100 * o['identified']:.3g} % "
              f"({result.settings['prior']}: {100 * o['prior']:.3g} %{noise}; no set does "
              f"better than {100 * v['lower bound']:.3g} %)", file=sys.stderr)
    if max_error is not None and "held-out" in v["overall"] \
            and v["overall"]["held-out"]["identified"] > max_error:
        report_path = Path(args.out).with_suffix(".report.md")
        write_text_atomic(report_path, report)
        print(f"rvm1 identify: {verdict(v, max_error)}; {args.out} not written (report "
              f"{report_path})", file=sys.stderr)
        return 1
    _write(args.out, text, report, v.get("held-out"), "prior", result.settings["prior"])
    print(f"wrote {args.out} ({load_check.name}): condition number "
          f"{result.condition_number:.4g}, {result.base.n_base} base parameters, torque "
          "residual RMS " + ", ".join(f"{x:.3g}" for x in result.estimate.residual_rms) + " N·m"
          + (f"; {verdict(v, max_error)}" if max_error is not None and "held-out" in v["overall"]
             else ""))
    return 0


def _write(out, text, report_text, held, other, other_label) -> None:
    """Write the set and ``<out>.report.md``; print the held-out errors beside ``other``'s."""
    report = Path(out).with_suffix(".report.md")
    write_text_atomic(out, text)
    write_text_atomic(report, report_text)
    if held is not None:
        print("held-out torque error per joint: "
              + ", ".join(f"{100 * e:.3g} %" for e in held["identified"])
              + f" ({other_label}: " + ", ".join(f"{100 * e:.3g} %" for e in held[other])
              + f"); report {report}")


def _identify_payload(args, data, arm, window, hold, cutoff) -> int:
    """``rvm1 identify --payload``: the payload on the known arm, its set and report."""
    from .identification_payload import identify_payload, payload_report, payload_toml
    from .parameters import loads
    result = identify_payload(data, arm, window=window, polyorder=args.polyorder,
                              torque_hold=hold, cutoff=cutoff, max_condition=args.max_condition,
                              holdout=args.holdout, checks=not args.skip_checks,
                              name=args.name or Path(args.out).stem)
    text = payload_toml(result)
    loads(text, str(args.out))                       # the file must load as it will be read
    _write(args.out, text, payload_report(result, data), result.validation.get("held-out"),
           "arm", f"{arm.name} alone")
    print(f"wrote {args.out}: {arm.name} with a payload of {result.mass:.4g} ± "
          f"{result.sd[0]:.2g} kg at {_short(result.com)} m (frame 5)")
    return 0


def register(sub):
    """The ``excite`` and ``identify`` subcommands."""
    from rvm1.verbs import add_verb
    p = add_verb(sub, "excite")
    p.add_argument("--out", required=True, help="scenario TOML to write, e.g. excite.toml")
    p.add_argument("--params", default="cad", help="parameter set (geometry; plant of the run)")
    p.add_argument("--frequency", type=float, default=0.2, help="base frequency [Hz]")
    p.add_argument("--harmonics", type=int, default=5, help=f"harmonics per joint (2 to {MAX_HARMONICS})")
    p.add_argument("--periods", type=int, default=2, help="periods in the scenario")
    p.add_argument("--centre-deg", nargs=5, type=float, default=DEFAULT_CENTRE_DEG,
                   metavar="DEG", help="centre of each joint's range [deg]")
    p.add_argument("--range-deg", nargs=5, type=float, default=DEFAULT_RANGE_DEG,
                   metavar="DEG", help="half range about the centre [deg]")
    p.add_argument("--qd-max-deg", nargs=5, type=float, default=DEFAULT_QD_DEG,
                   metavar="DEG/S", help="velocity limits [deg/s]")
    p.add_argument("--qdd-max-deg", nargs=5, type=float, default=DEFAULT_QDD_DEG,
                   metavar="DEG/S2", help="acceleration limits [deg/s²]")
    p.add_argument("--maxiter", type=int, default=40, help="optimiser iterations")
    p.add_argument("--seed", type=int, default=0, help="seed of the random start")
    p.set_defaults(func=_cmd_excite)

    p = add_verb(sub, "identify")
    p.add_argument("data", help="recording: rvm1's own <run>.csv or .npz, or a CSV with columns "
                   "t, q1..q5, [qd1..qd5], tau1..tau5 (SI; [deg] in a header is converted)")
    p.add_argument("--out", required=True, help="parameter TOML to write")
    p.add_argument("--name", help="set name (default: the output file's stem)")
    p.add_argument("--prior", default="cad",
                   help="geometry and prior for what torques cannot determine (cad, solid, TOML)")
    p.add_argument("--window", default="auto",
                   help="Savitzky-Golay window of the derivatives [s], or auto: its cut-off at "
                        "least 10x the motion's bandwidth, wider where the signal stands out "
                        "of its noise (default)")
    p.add_argument("--cutoff", default="auto",
                   help="cut-off of the parallel filter on regressor and torques [Hz], or "
                        "auto: 2x the motion's bandwidth (default)")
    p.add_argument("--polyorder", type=int, default=4, help="Savitzky-Golay degree")
    p.add_argument("--torque-held", nargs="?", type=float, const=True, default=None,
                   metavar="SECONDS",
                   help="tau is a command held for SECONDS from each sample (zero-order hold; "
                        "without SECONDS one sample interval; 0: measured, not held). Not "
                        "given: the run's step for a file of rvm1 run (its results folder "
                        "says it), else not held")
    p.add_argument("--max-error", type=float, metavar="PERCENT",
                   help="refuse to write a set whose held-out torque error over all joints "
                        "exceeds PERCENT, saying whether the data's own floor already does")
    p.add_argument("--max-condition", type=float, default=1e3,
                   help="refuse data whose base regressor is worse conditioned")
    p.add_argument("--prior-weight", type=float, default=1e-3, help="weight of the prior term")
    p.add_argument("--holdout", type=float, default=0.25,
                   help="share at the end of the recording kept out of the fit to validate it")
    p.add_argument("--closed-loop", action="store_true",
                   help="torques computed by a controller from the measured angles: "
                        "instrumental variables with the recorded reference (q_ref, qd_ref, "
                        "qdd_ref) as instruments")
    p.add_argument("--rotor-inertia", nargs="+", type=int, metavar="J",
                   help="also identify the rotor (armature) inertia seen at these joints "
                        "(3..5; the waist's and shoulder's act like ZZ1, ZZ2 and are refused); "
                        "written to the report and the file's record, not into the set")
    p.add_argument("--torque-offset", nargs="+", type=int, metavar="J",
                   help="also identify a constant torque offset of these joints (1..5)")
    p.add_argument("--payload", action="store_true",
                   help="the arm is the --prior set, known: identify only the payload on the "
                        "hand (mass, CoM, inertia) and write the arm with it merged")
    p.add_argument("--resample", action="store_true",
                   help="interpolate jittered time stamps onto a uniform grid (cubic splines)")
    p.add_argument("--skip-checks", action="store_true",
                   help="fit even if units, signs, scale or column order disagree with the prior")
    p.add_argument("--coulomb-velocity", type=float,
                   help="velocity scale of the Coulomb term [rad/s] (default: the prior's)")
    p.set_defaults(func=_cmd_identify)

