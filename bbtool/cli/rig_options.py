"""Options of the real rig (:mod:`bbtool.loops.rig`): the actual plant, saturation, noise and
disturbance, shared by ``simulate`` and ``montecarlo``."""

from __future__ import annotations

import argparse

from .common import (
    UsageError,
    add_lqr_integral_option,
    add_tau_max_option,
    finite_float,
    integer_at_least,
)

#: (flag, dest, metavar, help) of the actual-plant options; dests are ``actual_<key>``.
ACTUAL_OPTIONS = (
    ("--actual-m", "actual_m", "KG", "ball mass m of the actual plant [kg]"),
    ("--actual-R", "actual_R", "M", "ball radius R of the actual plant [m]"),
    ("--actual-J", "actual_J", "KG_M2", "beam inertia J of the actual plant [kg m^2]"),
    ("--actual-JB", "actual_JB", "KG_M2", "ball inertia J_B of the actual plant [kg m^2]"),
    ("--actual-g", "actual_g", "M_S2", "gravity g of the actual plant [m/s^2]"),
)


#: argparse type of ``--seed``: an integer >= 0.
seed_value = integer_at_least(0)


#: argparse type of ``--delay``: a whole number of samples, 0 or more (one for every parser).
_SAMPLE_COUNT = integer_at_least(0)


def add_rig_options(parser: argparse.ArgumentParser) -> None:
    """``--actual-*``, ``--tau-max``, ``--noise-std``, ``--noise-dt``, ``--seed``,
    ``--tau-dist``, ``--tau-dist-time``."""
    from ..loops.rig import DEFAULT_NOISE_DT

    group = parser.add_argument_group(
        "real rig (by default as designed: --actual-* are the design values)",
        "how the simulated loop differs from the design (by default not at all).  The "
        "TOML table [actual] takes the keys of [plant]",
    )
    for flag, dest, metavar, text in ACTUAL_OPTIONS:
        group.add_argument(
            flag, dest=dest, type=finite_float, default=None, metavar=metavar,
            help=text,
        )
    add_tau_max_option(parser, group)
    group.add_argument(
        "--noise-std", type=finite_float, default=0.0, metavar="M",
        help="std of the noise on the measured r [m] (default 0).  White noise, std >= 0",
    )
    group.add_argument(
        "--noise-dt", type=finite_float, default=DEFAULT_NOISE_DT, metavar="S",
        help=f"spacing of the noise samples [s] (default {DEFAULT_NOISE_DT:g}).  Positive; the "
        "samples are joined linearly",
    )
    group.add_argument(
        "--seed", type=seed_value, default=0, metavar="N",
        help="seed of the noise and Monte Carlo draws (default 0).  The same seed gives "
        "the same outputs",
    )
    group.add_argument(
        "--tau-dist", type=finite_float, default=0.0, metavar="N_M",
        help="torque disturbance on the beam [N m] (default 0).  Constant, from "
        "--tau-dist-time on",
    )
    group.add_argument(
        "--tau-dist-time", type=finite_float, default=0.0, metavar="S",
        help="time the disturbance starts [s] (default 0).  At least 0",
    )


def rig_from_args(args: argparse.Namespace, setup):
    """The :class:`bbtool.loops.rig.Rig` of the options and of ``[actual]`` in ``--config``."""
    from ..files.config import PLANT_KEYS, resolve_actual_plant
    from ..loops.rig import Rig

    overrides = {key: getattr(args, f"actual_{key}", None) for key in PLANT_KEYS}
    actual = resolve_actual_plant(setup.plant, getattr(args, "config", None), overrides)
    return Rig(
        actual=actual,
        tau_max=args.tau_max,
        noise_std=args.noise_std,
        noise_dt=args.noise_dt,
        seed=args.seed,
        tau_dist=args.tau_dist,
        tau_dist_time=args.tau_dist_time,
        angle_noise_std=getattr(args, "angle_noise_std", 0.0),
        angle_resolution=getattr(args, "angle_resolution", 0.0),
        tau_resolution=getattr(args, "tau_resolution", 0.0),
        delay=getattr(args, "delay", 0),
    )


def add_firmware_options(parser: argparse.ArgumentParser) -> None:
    """The sampled-data firmware of a real rig (bbtool.loops.sampled, bbtool.design.rig_observer):
    ``--measure``, ``--disturbance-observer``, ``--disturbance-pole``, ``--kalman-wd``,
    ``--angle-noise-std``, ``--angle-resolution``, ``--tau-resolution``, ``--delay``."""
    group = parser.add_argument_group(
        "rig firmware (with --sample-time)",
        "what the sampled-data controller measures and estimates, and its delay and "
        "quantization (defaults: the paper's loop)",
    )
    group.add_argument(
        "--measure", nargs="+", choices=("r", "theta"), default=None, metavar="SIGNAL",
        help="r (default)|r theta: what the observer reads.  r: the ball position (the "
        "paper); r theta: also the beam angle of an encoder",
    )
    group.add_argument(
        "--disturbance-observer", action="store_true",
        help="estimate and cancel a constant torque disturbance.  It (or a model error) is "
        "a fifth observer state, fed forward (observer-based integral action); any design, "
        "either --measure",
    )
    group.add_argument(
        "--disturbance-pole", type=finite_float, default=None, metavar="P",
        help="disturbance state's observer pole [1/s] (default -3).  Negative; --design "
        "paper, ltv",
    )
    group.add_argument(
        "--kalman-wd", type=finite_float, default=None, metavar="WD",
        help="lqr: disturbance random-walk intensity (default 1).  In the Kalman-Bucy "
        "filter of --design lqr, in (N m)^2/s, > 0",
    )
    group.add_argument(
        "--angle-noise-std", type=finite_float, default=0.0, metavar="RAD",
        help="std of the noise on the measured theta [rad] (default 0).  White noise on "
        "the beam angle the encoder reads",
    )
    group.add_argument(
        "--angle-resolution", type=finite_float, default=0.0, metavar="RAD",
        help="angle encoder resolution [rad] (default 0: none).  E.g. 0.0015339808 = "
        "2 pi / 4096",
    )
    group.add_argument(
        "--tau-resolution", type=finite_float, default=0.0, metavar="N_M",
        help="torque command resolution [N m] (default 0: none).  The actuator's "
        "quantization",
    )
    group.add_argument(
        "--delay", type=_SAMPLE_COUNT, default=0, metavar="N",
        help="samples of delay (default 0).  tau_k is computed from the measurement of "
        "sample k - N",
    )


def firmware_fields(args: argparse.Namespace) -> dict:
    """The Scenario fields of the firmware options (measure, disturbance observer)."""
    from ..studies.scenarios import Scenario

    fields = {
        "measure": tuple(args.measure) if getattr(args, "measure", None) else ("r",),
        "disturbance_observer": bool(getattr(args, "disturbance_observer", False)),
    }
    pole = getattr(args, "disturbance_pole", None)
    for flag, value in (("--disturbance-pole", pole),
                        ("--kalman-wd", getattr(args, "kalman_wd", None))):
        if value is not None and not fields["disturbance_observer"]:
            raise UsageError(f"{flag} tunes the disturbance observer: add --disturbance-observer")
    if getattr(args, "kalman_wd", None) is not None and getattr(args, "design", "lqr") != "lqr":
        raise UsageError("--kalman-wd applies to --design lqr only (the others take "
                         "--disturbance-pole)")
    fields["disturbance_pole"] = Scenario.disturbance_pole if pole is None else pole
    return fields


def add_integral_option(parser: argparse.ArgumentParser) -> None:
    """``--integral P``: integral action with the extra closed-loop pole P [1/s]."""
    parser.add_argument(
        "--integral", type=finite_float, default=None, metavar="P",
        help="integral action, 5th pole P [1/s] (default none).  On r - r*, P < 0; the "
        "5-state design: frozen-time placement for --design paper, exact LTV placement for "
        "--design ltv; --design lqr takes --lqr-qi instead",
    )
    add_lqr_integral_option(parser)


def add_sample_time_option(parser: argparse.ArgumentParser) -> None:
    """``--sample-time TS``: a sampled-data controller (bbtool.loops.sampled)."""
    parser.add_argument(
        "--sample-time", type=finite_float, default=None, metavar="S",
        help="sampled-data period [s] (default: continuous).  The "
        "controller (and the observer, discretized by forward Euler) runs in discrete time "
        "with a zero-order hold on tau; the plant stays continuous; 0 < period < t_end",
    )
