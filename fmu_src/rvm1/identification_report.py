"""The report of ``rvm1 identify`` (``<out>.report.md``) and its verdict on a target.

Split from :mod:`rvm1.identify_cli` (which writes the set and runs the verb) to keep each
file short; the parameter file's record uses :func:`term_lines` too.
"""

from __future__ import annotations

from .parameters import N_JOINTS

__all__ = ["identification_report", "verdict", "term_lines"]


def term_lines(result, indent) -> list:
    """The optional model terms (rotor inertia, offsets) with their uncertainty."""
    t = result.terms
    if not len(t):
        return []
    return ([f"{indent[:-2]}model terms beside the set (the parameter format and the plant "
             "carry none of them; given the set above, ± 1 sigma):"]
            + [f"{indent}{name} ({text}) = {v:.6g} ± {sd:.2g} {unit}" for name, text, v, sd, unit
               in zip(t.names, t.descriptions, result.term_values, result.term_sd, t.units)])


def identification_report(result, data, max_error: float | None = None,
                          hold_from: str = "") -> str:
    """``summary.md``-style report of an identification: data, fit, optimiser, plausibility.

    Fit: relative RMS torque error per joint and over all joints on the training part and
    on the held-out end of the recording, for the identified and the prior set, and the
    held-out data's floor; against ``max_error`` (a share) if given. Plausibility: each
    written value against the prior's, and whether the torques determine it.
    ``hold_from`` says where the torque hold was taken from (:func:`rvm1.identification_read.run_step`).
    """
    from .identification import value_uncertainty

    v, sol, st = result.validation, result.solve, result.settings
    lines = [f"# Identification of {result.robot.name}", "",
             f"- recording: {data.source}, {len(data.t)} samples at {1 / data.dt:.6g} Hz",
             f"- columns: {data.columns or 't, q, tau' + (', qd' if data.qd is not None else '')}",
             f"- motion bandwidth {st['bandwidth']:.4g} Hz; derivatives: Savitzky-Golay window "
             f"{st['window']:.4g} s ({st['window_from']}), degree {st['polyorder']}"
             + (f", torque held {_hold_text(st['torque_hold'], data.dt)}{hold_from}"
                if st["torque_hold"] else ""),
             f"- parallel filter (regressor and torques): Butterworth cut-off {st['cutoff']:.4g} Hz "
             f"({st['cutoff_from']}), zero phase; decimated by {st['decimation']}",
             f"- samples after the derivative filter: {v['samples']['filtered']}; after "
             f"decimation training "
             f"{v['samples']['training']}, held out (the end of the recording) "
             f"{v['samples']['held-out']}",
             f"- condition number of the base regressor: {result.condition_number:.4g}",
             f"- base parameters by {result.estimate.method.upper()}"
             + (" (closed loop: instruments from the tracked reference)" if result.iv else ""),
             *term_lines(result, "  - "),
             "", "## Torque fit (relative RMS error per joint, parallel-filtered torques)", "",
             "| part | set | " + " | ".join(f"joint {j + 1}" for j in range(N_JOINTS)) + " |",
             "|---|---|" + "---|" * 5]
    for part in ("training", "held-out"):
        for label in ("identified", "prior"):
            if part in v:
                lines.append(f"| {part} | {label if label == 'identified' else st['prior']} | "
                             + " | ".join(f"{100 * e:.3g} %" for e in v[part][label]) + " |")
    lines += ["", "## Torque fit over all joints (one figure per part)", "",
              "RMS over joints and samples of the torque error over the RMS of the measured "
              "torques (parallel-filtered); the gravity-loaded joints dominate it. Noise "
              "floor: what an exact set would score on data this noisy (estimated from the "
              "recording's own noise levels); lower bound: the held-out part's own "
              "least-squares fit, which no set of the model beats (docs/identification.md, "
              "\"What the held-out figure can reach\").", "",
              f"| part | identified | {st['prior']} | noise floor | lower bound |",
              "|---|---|---|---|---|"]
    for part, o in v["overall"].items():
        floors = " | "
        if part == "held-out":
            noise = ("not estimated (closed loop)" if v["noise floor"] is None
                     else f"{100 * v['noise floor']:.3g} %")
            floors = f"{noise} | {100 * v['lower bound']:.3g} %"
        lines.append(f"| {part} | {100 * o['identified']:.3g} % | {100 * o['prior']:.3g} % | "
                     f"{floors} |")
    if max_error is not None and "held-out" in v["overall"]:
        lines += ["", f"Target (--max-error): {verdict(v, max_error)}"]
    lines += ["", "## Consistent fit (semidefinite program)", "",
              f"- status: {sol.status}",
              f"- objective {sol.objective:.10g}, certified duality gap {sol.gap:.3g}, "
              f"{sol.newton_steps} Newton steps",
              "- margin per link (smallest eigenvalue of J relative to the prior's J; the "
              "floor is 0.001): " + ", ".join(f"{m:.3g}" for m in sol.margin),
              "", f"## Values against the prior {st['prior']}", "",
              "| value | prior | identified | change | sd | set by |", "|---|---|---|---|---|---|"]
    sd, from_prior = value_uncertainty(result)
    prior_links = {l.name: l for l in result.prior.links}
    for link in result.robot.links:
        p = prior_links[link.name]
        rows = [("mass", p.mass, link.mass)] + [
            (f"com.{a}", p.com[k], link.com[k]) for k, a in enumerate("xyz")] + [
            (f"inertia.{a}{a}", p.inertia[k, k], link.inertia[k, k]) for k, a in enumerate("xyz")]
        for key, old, new in rows:
            full = f"links.{link.name}.{key.split('.')[0] if key.startswith('com') else key}"
            change = (f"{100 * (new - old) / abs(old):+.3g} %" if abs(old) > 1e-12
                      else f"{new - old:+.3g}")
            s = sd.get(full, "")
            s = s if isinstance(s, str) else f"{s:.3g}"
            by = "prior" if from_prior.get(full) else "torques"
            lines.append(f"| {link.name}.{key} | {old:.6g} | {new:.6g} | {change} | {s} | {by} |")
    lines.append("")
    return "\n".join(lines)


def verdict(validation, max_error) -> str:
    """Whether the identified set's overall held-out error meets ``max_error`` (a share),
    and if not whether data this noisy allow it at all (their noise floor,
    :func:`rvm1.identification_floor.noise_floor`, and the held-out part's lower bound)."""
    err, floor = validation["overall"]["held-out"]["identified"], validation["noise floor"]
    bound = validation["lower bound"]
    head = (f"held-out torque error over all joints {100 * err:.3g} % against the target "
            f"{100 * max_error:.3g} %")
    remedy = "record velocities, less noise, or a longer or slower excitation"
    if err <= max_error:
        return head + ": met"
    if bound > max_error:
        return (head + f": not met, and out of reach of these data: no parameter set of the "
                f"model predicts these held-out torques better than {100 * bound:.3g} % (the "
                "noise of the torques and what the angles' noise does to their derivatives); "
                + remedy)
    if floor is not None and floor > max_error:
        return (head + f": not met, and likely out of reach of data this noisy: an exact set "
                f"would score about {100 * floor:.3g} % on them (estimated from their noise); "
                + remedy)
    return (head + ": not met" + (f", though an exact set would score about {100 * floor:.3g} "
                                  "% on data this noisy" if floor is not None else "")
            + ": the fit may fall short (try --window, --cutoff, or --closed-loop for a "
            "controller's torques)")


def _hold_text(hold, dt) -> str:
    """How long the torques were held, for the report."""
    return f"one sample ({dt:.4g} s)" if hold is True else f"{float(hold):.4g} s"
