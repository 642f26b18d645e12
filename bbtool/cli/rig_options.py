"""Options of the closed loops on a real rig (:mod:`bbtool.loops.rig`): the actual plant,
saturation, noise and disturbance, integral action, the sampled-data firmware; shared by
``simulate``, ``montecarlo``, ``compare`` and ``export``."""

from __future__ import annotations

import argparse
import dataclasses

from ..design.weights import DEFAULT_DISTURBANCE_POLE, DEFAULT_LQR_QI
from .common import (
    UsageError,
    add_shared_option,
    finite_float,
    integer_at_least,
    scenario_from_args,
)

#: (flag, dest, metavar, help) of the actual-plant options; dests are ``actual_<key>``.
ACTUAL_OPTIONS = (
    ("--actual-m", "actual_m", "KG", "ball mass m of the actual plant [kg]"),
    ("--actual-R", "actual_R", "M", "ball radius R of the actual plant [m]"),
    ("--actual-J", "actual_J", "KG_M2", "beam inertia J of the actual plant [kg m^2]"),
    ("--actual-JB", "actual_JB", "KG_M2", "ball inertia J_B of the actual plant [kg m^2]"),
    ("--actual-g", "actual_g", "M_S2", "gravity g of the actual plant [m/s^2]"),
)

#: The :class:`bbtool.loops.rig.Rig` fields given by an option of the same name.
_RIG_FIELDS = ("tau_max", "noise_std", "noise_dt", "seed", "tau_dist", "tau_dist_time",
               "angle_noise_std", "angle_resolution", "tau_resolution", "delay")


def add_loop_options(parser: argparse.ArgumentParser) -> None:
    """The options of a closed loop on a real rig: ``--integral`` and ``--lqr-qi``,
    ``--sample-time``, the real rig (``--actual-*``, ``--tau-max``, ``--noise-std``,
    ``--noise-dt``, ``--seed``, ``--tau-dist``, ``--tau-dist-time``) and its firmware
    (:func:`add_firmware_options`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    from ..loops.rig import DEFAULT_NOISE_DT

    parser.add_argument(
        "--integral", type=finite_float, default=None, metavar="P",
        help="integral action, 5th pole P [1/s] (default none).  On r - r*, P < 0; the "
        "5-state design: frozen-time placement for --design paper, exact LTV placement for "
        "--design ltv; --design lqr takes --lqr-qi instead",
    )
    parser.add_argument(
        "--lqr-qi", type=finite_float, metavar="Q_I", default=None,
        help="lqr integral action: weight Q_I (default none).  The LQR of "
        "the 5-state system augmented with z' = r - r*, Q_I > 0 the weight of z "
        "[1/(m^2 s^2)] in the cost (the LQR places no poles, so it takes no --integral P; "
        f"{DEFAULT_LQR_QI:g} is the documented default of the API, "
        "bbtool.design.weights.DEFAULT_LQR_QI)",
    )
    parser.add_argument(
        "--sample-time", type=finite_float, default=None, metavar="S",
        help="sampled-data period [s] (default: continuous).  The "
        "controller (and the observer, discretized by forward Euler) runs in discrete time "
        "with a zero-order hold on tau; the plant stays continuous; 0 < period < t_end",
    )
    group = parser.add_argument_group(
        "real rig (by default as designed: --actual-* are the design values)",
        "how the simulated loop differs from the design (by default not at all).  The "
        "TOML table [actual] takes the keys of [plant]",
    )
    for flag, dest, metavar, text in ACTUAL_OPTIONS:
        group.add_argument(flag, dest=dest, type=finite_float, default=None, metavar=metavar,
                           help=text)
    add_shared_option(parser, "--tau-max", group)
    for flag, keywords in (
        ("--noise-std", dict(
            type=finite_float, default=0.0, metavar="M",
            help="std of the noise on the measured r [m] (default 0).  White noise, std >= 0")),
        ("--noise-dt", dict(
            type=finite_float, default=DEFAULT_NOISE_DT, metavar="S",
            help=f"spacing of the noise samples [s] (default {DEFAULT_NOISE_DT:g}).  Positive; "
            "the samples are joined linearly")),
        ("--seed", dict(
            type=integer_at_least(0), default=0, metavar="N",
            help="seed of the noise and Monte Carlo draws (default 0).  The same seed gives "
            "the same outputs")),
        ("--tau-dist", dict(
            type=finite_float, default=0.0, metavar="N_M",
            help="torque disturbance on the beam [N m] (default 0).  Constant, from "
            "--tau-dist-time on")),
        ("--tau-dist-time", dict(
            type=finite_float, default=0.0, metavar="S",
            help="time the disturbance starts [s] (default 0).  At least 0")),
    ):
        group.add_argument(flag, **keywords)
    add_firmware_options(parser)


def refuse_observer_options(args: argparse.Namespace) -> None:
    """UsageError for an observer's option (``--xhat0``, ``--dxhat0``, ``--observer-poles``)
    given to a state-feedback loop.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    """
    if args.controller != "state":
        return
    for flag in ("--xhat0", "--dxhat0", "--observer-poles"):
        if getattr(args, flag[2:].replace("-", "_"), None) is not None:
            raise UsageError(f"{flag} applies to --controller output only")


def loop_scenario(args: argparse.Namespace, setup, keep_ideal_rig: bool = False):
    """The :class:`bbtool.studies.scenarios.Scenario` of the options of
    :func:`add_loop_options` and of the loop (``scenario_from_args``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    setup : bbtool.files.config.Setup
        Plant, maneuver and horizon.
    keep_ideal_rig : bool
        Keep a rig that differs from the design in nothing (else ``rig`` is None then).

    Returns
    -------
    Scenario
        The scenario, with its rig, integral pole and firmware.
    """
    from ..files.config import PLANT_KEYS, resolve_actual_plant
    from ..loops.rig import Rig

    scenario = scenario_from_args(args, setup, args.controller)
    overrides = {key: getattr(args, f"actual_{key}", None) for key in PLANT_KEYS}
    actual = resolve_actual_plant(setup.plant, getattr(args, "config", None), overrides)
    rig = Rig(actual=actual, **{name: getattr(args, name) for name in _RIG_FIELDS})
    return dataclasses.replace(scenario, rig=rig if keep_ideal_rig or not rig.ideal else None,
                               integral_pole=args.integral, **_firmware_fields(args))


#: (flag, argparse keywords) of the firmware options after --measure (rig firmware group).
_FIRMWARE_OPTIONS = (
    ("--disturbance-observer", dict(
        action="store_true",
        help="estimate and cancel a constant torque disturbance.  It (or a model error) is "
        "a fifth observer state, fed forward (observer-based integral action); any design, "
        "either --measure")),
    ("--disturbance-pole", dict(
        type=finite_float, default=None, metavar="P",
        help=f"disturbance state's observer pole [1/s] (default {DEFAULT_DISTURBANCE_POLE:g}).  "
        "Negative; --design paper, ltv")),
    ("--kalman-wd", dict(
        type=finite_float, default=None, metavar="WD",
        help="lqr: disturbance random-walk intensity (default 1).  In the Kalman-Bucy "
        "filter of --design lqr, in (N m)^2/s, > 0")),
    ("--angle-noise-std", dict(
        type=finite_float, default=0.0, metavar="RAD",
        help="std of the noise on the measured theta [rad] (default 0).  White noise on "
        "the beam angle the encoder reads")),
    ("--angle-resolution", dict(
        type=finite_float, default=0.0, metavar="RAD",
        help="angle encoder resolution [rad] (default 0: none).  E.g. 0.0015339808 = "
        "2 pi / 4096")),
    ("--tau-resolution", dict(
        type=finite_float, default=0.0, metavar="N_M",
        help="torque command resolution [N m] (default 0: none).  The actuator's "
        "quantization")),
    ("--delay", dict(
        type=integer_at_least(0), default=0, metavar="N",
        help="samples of delay (default 0).  tau_k is computed from the measurement of "
        "sample k - N")),
)


def add_firmware_options(parser: argparse.ArgumentParser) -> None:
    """The sampled-data firmware of a real rig (bbtool.loops.sampled, bbtool.design.rig_observer):
    ``--measure``, ``--disturbance-observer``, ``--disturbance-pole``, ``--kalman-wd``,
    ``--angle-noise-std``, ``--angle-resolution``, ``--tau-resolution``, ``--delay``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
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
    for flag, keywords in _FIRMWARE_OPTIONS:
        group.add_argument(flag, **keywords)


def _firmware_fields(args: argparse.Namespace) -> dict:
    """The Scenario fields of the firmware options (measure, disturbance observer)."""
    from ..studies.scenarios import Scenario

    if not args.disturbance_observer:
        for flag, value in (("--disturbance-pole", args.disturbance_pole),
                            ("--kalman-wd", args.kalman_wd)):
            if value is not None:
                raise UsageError(
                    f"{flag} tunes the disturbance observer: add --disturbance-observer"
                )
    if args.kalman_wd is not None and args.design != "lqr":
        raise UsageError("--kalman-wd applies to --design lqr only (the others take "
                         "--disturbance-pole)")
    pole = args.disturbance_pole
    return {"measure": tuple(args.measure or ("r",)),
            "disturbance_observer": args.disturbance_observer,
            "disturbance_pole": Scenario.disturbance_pole if pole is None else pole}
