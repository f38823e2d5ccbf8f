"""``robopid tune``: λ-tuning (eq 25), Ms (eq 27), Mn (eq 26), or the smallest λ meeting a spec."""

from __future__ import annotations

import argparse
import json
import math

from .common import PROG, UsageError

#: Significant digits of the numbers ``robopid tune --json`` prints: the gains are exact
#: fractions of λ, and 12 digits drop the last-bit noise of their floating-point evaluation
#: (kp = 1/0.2² prints 25.0, not 24.999999999999996).
JSON_DIGITS = 12


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "λ-tuning of the PID (eq 25): gains, Ms (eq 27) and Mn (eq 26) for a given λ, "
        "or the smallest λ that meets --max-mn / --max-ms."
    )
    parser.add_argument("--lambda", dest="lam", type=float, metavar="L", help="closed-loop time constant λ, s")
    parser.add_argument("--max-mn", dest="max_mn", type=float, metavar="X", help="upper bound on Mn = kd/Tf, 1/s²")
    parser.add_argument("--max-ms", dest="max_ms", type=float, metavar="Y", help="upper bound on Ms (> 1)")
    parser.add_argument(
        "--step",
        dest="step",
        type=float,
        default=0.0,
        metavar="H",
        help="controller sample period h, s: Ms of the sampled loop (default 0: ideal loop)",
    )
    parser.add_argument(
        "--delay-steps",
        dest="delay_steps",
        type=int,
        default=0,
        metavar="N",
        help="extra loop delay in whole steps (needs --step; default 0)",
    )
    parser.add_argument("--json", action="store_true",
                        help=f"print one JSON object instead of a table (numbers to {JSON_DIGITS} significant digits)")


def _json_number(value: float):
    """``value`` rounded to :data:`JSON_DIGITS` significant digits; None (JSON null) if not finite."""
    return float(f"{value:.{JSON_DIGITS}g}") if math.isfinite(value) else None


def run(args: argparse.Namespace) -> int:
    from robopid.control.analysis import (
        SpecificationError,
        choose_lambda,
        max_sensitivity,
        noise_sensitivity,
    )
    from robopid.control.tuning import lambda_tuning

    prefix = f"{PROG} tune: error:"
    if not math.isfinite(args.step) or args.step < 0.0:
        raise UsageError(f"{prefix} argument --step: expected a sample period >= 0 s, got {args.step!r}")
    if args.delay_steps < 0:
        raise UsageError(f"{prefix} argument --delay-steps: expected an integer >= 0, got {args.delay_steps!r}")
    if args.delay_steps > 0 and args.step == 0.0:
        raise UsageError(f"{prefix} argument --delay-steps: needs --step > 0, got --step {args.step!r}")
    spec_given = args.max_mn is not None or args.max_ms is not None
    if args.lam is not None and spec_given:
        raise UsageError(f"{prefix} argument --lambda: not allowed with --max-mn/--max-ms")
    if args.lam is None and not spec_given:
        raise UsageError(f"{prefix} one of the arguments --lambda --max-mn --max-ms is required")

    result: dict[str, object]
    if args.lam is not None:
        if not math.isfinite(args.lam) or args.lam <= 0.0:
            raise UsageError(f"{prefix} argument --lambda: expected a positive time constant in s, got {args.lam!r}")
        gains = lambda_tuning(args.lam)
        ms = max_sensitivity(gains, args.step, args.delay_steps)
        active = None
    else:
        try:
            choice = choose_lambda(
                max_ms=args.max_ms, max_mn=args.max_mn, step_size_s=args.step, delay_steps=args.delay_steps
            )
        except SpecificationError as exc:
            option = "--" + exc.parameter.replace("_", "-")
            raise UsageError(f"{prefix} argument {option}: {exc}") from None
        gains, ms, active = choice.gains, choice.Ms, choice.active_constraint
    mn = noise_sensitivity(gains)

    result = {
        "lambda": _json_number(gains.lam),
        "kp": _json_number(gains.kp),
        "ki": _json_number(gains.ki),
        "kd": _json_number(gains.kd),
        "Tf": _json_number(gains.Tf),
        "Ms": _json_number(ms),
        "Mn": _json_number(mn),
        "step_size_s": _json_number(args.step),
        "delay_steps": args.delay_steps,
    }
    if active is not None:
        result["active_constraint"] = active
    if args.json:
        print(json.dumps(result))
        return 0

    loop = "ideal loop" if args.step == 0.0 else f"loop sampled at h = {args.step:g} s, ZOH"
    if args.delay_steps:
        loop += f", +{args.delay_steps} step delay"
    ms_text = f"{ms:.6f}" if math.isfinite(ms) else "inf (closed loop unstable)"
    lines = [
        f"lambda  {gains.lam:.6g} s      closed-loop time constant (4 poles at -1/lambda)",
        f"kp      {gains.kp:.6g} 1/s^2",
        f"ki      {gains.ki:.6g} 1/s^3",
        f"kd      {gains.kd:.6g} 1/s",
        f"Tf      {gains.Tf:.6g} s",
        f"Ms      {ms_text}      max sensitivity (eq 27), {loop}",
        f"Mn      {mn:.6g} 1/s^2      noise sensitivity kd/Tf (eq 26)",
    ]
    if active is not None:
        limit = args.max_ms if active == "max_ms" else args.max_mn
        lines.append(f"active constraint: {active.replace('_', '-')} {limit:g}")
    print("\n".join(lines))
    return 0
