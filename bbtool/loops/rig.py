"""The real rig: how the simulated plant and its surroundings differ from the design model.

Every design of bbtool uses the model of section 2 with the parameters of ``[plant]``
(:class:`bbtool.base.parameters.PlantParameters`).  A :class:`Rig` says how the *simulated*
loop differs from that ideal:

* ``actual``: the plant that is simulated (eq. (1)-(2) with other m, R, J, J_B, g);
  the nominal and the gains stay those of the design plant;
* ``tau_max``: the actuator saturates, |tau_sat| <= tau_max [N m];
* ``noise_std``: the measured ball position is r + n(t) [m], n an exogenous input
  ``r_noise``: independent Gaussian samples of standard deviation ``noise_std`` every
  ``noise_dt`` seconds, joined linearly (the interpolation python-control applies to
  the input array ``U`` of ``input_output_response``; a step-wise held noise would put
  a discontinuity in the right-hand side every ``noise_dt`` seconds);
* ``tau_dist``: a constant torque disturbance [N m] from ``tau_dist_time`` on, the
  exogenous input ``tau_dist`` added to the actuator's output (sampled on the same
  input grid, so its step is a ramp over one ``noise_dt`` interval).

The loop of :func:`rig_loop` is an ordinary interconnection with the named inputs
:data:`EXOGENOUS_INPUTS` and two blocks more than the ideal loop::

    plant ──r──> sensor (r + r_noise) ──r_measured──> controller / observer
    controller ──tau──> actuator (clip to ±tau_max, + tau_dist) ──tau_applied──> plant
                           └──tau_sat──> observer (the torque the controller knows)

Noise of run ``index`` comes from ``numpy.random.default_rng([seed, index])`` alone
(:func:`noise_samples`), so a run is reproducible on its own, whatever else is run with
it; a single ``bbtool simulate`` is run 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import ParameterError
from ..base.parameters import PlantParameters
from ..base.validate import real_number
from ..design.loop import EXOGENOUS_INPUTS, RIG_OUTPUTS

__all__ = [
    "EXOGENOUS_INPUTS",
    "RIG_OUTPUTS",
    "DEFAULT_NOISE_DT",
    "Rig",
    "noise_samples",
    "NoiseStream",
    "input_grid",
    "check_input_grid",
    "exogenous_inputs",
    "rig_loop",
    "saturated_fraction",
    "simulate_rig_run",
]

#: Default spacing of the noise samples [s].
DEFAULT_NOISE_DT = 1e-3

#: Longest measurement delay of the sampled loop [samples].
MAX_DELAY = 1000

#: Key of the angle noise's generator: ``default_rng([seed, index, ANGLE_NOISE_STREAM])``
#: (the r noise has ``[seed, index]``, a Monte Carlo run's parameters ``[seed, index, 1]``).
ANGLE_NOISE_STREAM = 2


def _nonnegative(name: str, value, unit: str) -> float:
    """``value`` as a finite float >= 0, by the rule of
    :func:`bbtool.base.validate.real_number` (numpy numbers yes, strings and booleans no)."""
    number = _finite(name, value, unit)
    if number < 0.0:
        raise ParameterError(f"{name} must be a finite number >= 0 [{unit}], got {value!r}",
                             parameter=name)  # fmt: skip
    return number


def _finite(name: str, value, unit: str) -> float:
    return real_number(value, f"{name} [{unit}]", parameter=name)


@dataclass(frozen=True)
class Rig:
    """How the simulated loop differs from the design (see the module docstring).

    Parameters
    ----------
    actual : PlantParameters, optional
        The simulated plant; None: the design plant.
    tau_max : float, optional
        Actuator limit on |tau| [N m] (> 0); None: no saturation.
    noise_std : float
        Standard deviation of the noise on the measured r [m] (>= 0).
    noise_dt : float
        Spacing of the noise samples [s] (> 0), also the grid of the input array.
    seed : int
        Seed of the noise (>= 0).
    tau_dist : float
        Constant torque disturbance [N m].
    tau_dist_time : float
        Time the disturbance starts [s] (>= 0).
    angle_noise_std : float
        Standard deviation of the noise on the measured beam angle [rad] (>= 0; sampled
        loop only).
    angle_resolution : float
        Resolution of the angle encoder [rad] (>= 0, 0: none; sampled loop only).
    tau_resolution : float
        Resolution of the actuator's command [N m] (>= 0, 0: none; sampled loop only).
    delay : int
        Samples between a measurement and the torque computed from it (0 to
        :data:`MAX_DELAY`; sampled loop only).


    Examples
    --------
    >>> from bbtool.base.parameters import PAPER_PLANT
    >>> rig = Rig(tau_max=0.5, noise_std=1e-3)
    >>> rig.plant(PAPER_PLANT) == PAPER_PLANT     # no actual plant: the design's is simulated
    True
    >>> Rig(noise_std=-1e-3)
    Traceback (most recent call last):
    ...
    bbtool.base.errors.ParameterError: noise_std must be a finite number >= 0 [m], got -0.001
    """

    actual: PlantParameters | None = None
    tau_max: float | None = None
    noise_std: float = 0.0
    noise_dt: float = DEFAULT_NOISE_DT
    seed: int = 0
    tau_dist: float = 0.0
    tau_dist_time: float = 0.0
    #: Standard deviation of white noise on the measured beam angle [rad] (>= 0; sampled loop).
    angle_noise_std: float = 0.0
    #: Resolution of the angle encoder [rad] (>= 0, 0: none; e.g. 2 pi / 4096; sampled loop).
    angle_resolution: float = 0.0
    #: Resolution of the actuator's command [N m] (>= 0, 0: none; sampled loop).
    tau_resolution: float = 0.0
    #: Samples N between a measurement and the torque computed from it (>= 0; sampled loop).
    delay: int = 0

    def __post_init__(self) -> None:
        if self.actual is not None and not isinstance(self.actual, PlantParameters):
            raise ParameterError(
                f"actual must be a PlantParameters, got {type(self.actual).__name__}"
            )
        if self.tau_max is not None:
            tau_max = _nonnegative("tau_max", self.tau_max, "N m")
            if tau_max == 0.0:
                raise ParameterError("tau_max must be positive [N m], got 0")
            object.__setattr__(self, "tau_max", tau_max)
        object.__setattr__(self, "noise_std", _nonnegative("noise_std", self.noise_std, "m"))
        noise_dt = _nonnegative("noise_dt", self.noise_dt, "s")
        if noise_dt == 0.0:
            raise ParameterError("noise_dt must be positive [s], got 0")
        object.__setattr__(self, "noise_dt", noise_dt)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or (
            self.seed < 0
        ):
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")
        object.__setattr__(self, "tau_dist", _finite("tau_dist", self.tau_dist, "N m"))
        object.__setattr__(
            self, "tau_dist_time", _nonnegative("tau_dist_time", self.tau_dist_time, "s")
        )
        for name, unit in (("angle_noise_std", "rad"), ("angle_resolution", "rad"),
                           ("tau_resolution", "N m")):
            object.__setattr__(self, name, _nonnegative(name, getattr(self, name), unit))
        if isinstance(self.delay, bool) or not isinstance(self.delay, int | np.integer) or not (
            0 <= self.delay <= MAX_DELAY
        ):
            raise ParameterError(
                f"delay must be an integer number of samples from 0 to {MAX_DELAY}, got "
                f"{self.delay!r}"
            )
        object.__setattr__(self, "delay", int(self.delay))

    @property
    def firmware(self) -> bool:
        """Whether a setting of the sampled loop only is used: angle noise or resolution,
        torque resolution, delay (:mod:`bbtool.loops.sampled`)."""
        return bool(self.angle_noise_std or self.angle_resolution or self.tau_resolution
                    or self.delay)

    @property
    def has_inputs(self) -> bool:
        """Whether the exogenous inputs are not identically zero."""
        return self.noise_std > 0.0 or self.tau_dist != 0.0

    @property
    def ideal(self) -> bool:
        """No mismatch, saturation, noise or disturbance: the loop of
        :mod:`bbtool.loops.diagram`."""
        return (self.actual is None and self.tau_max is None and not self.has_inputs
                and not self.firmware)

    def plant(self, design: PlantParameters) -> PlantParameters:
        """The simulated plant: ``actual``, or the design plant.

        Parameters
        ----------
        design : PlantParameters
            The plant the controller was designed for.

        Returns
        -------
        PlantParameters
            The plant simulated.
        """
        return self.actual or design

    def summary(self, design: PlantParameters) -> dict:
        """The rig's settings for a JSON document (``actual_plant`` in SI units).

        Parameters
        ----------
        design : PlantParameters
            The plant the controller was designed for.

        Returns
        -------
        dict
            The settings, JSON-serializable.
        """
        actual = self.plant(design)
        return {
            "actual_plant": {k: getattr(actual, k) for k in ("m", "R", "J", "J_B", "g")},
            "tau_max": self.tau_max,
            "noise_std": self.noise_std,
            "noise_dt": self.noise_dt,
            "seed": int(self.seed),
            "tau_dist": self.tau_dist,
            "tau_dist_time": self.tau_dist_time,
            **({"angle_noise_std": self.angle_noise_std,
                "angle_resolution": self.angle_resolution,
                "tau_resolution": self.tau_resolution,
                "delay_samples": self.delay} if self.firmware else {}),
        }


#: Most input samples of one run (a finer grid would only exhaust memory and time).
MAX_INPUT_SAMPLES = 1_000_000


def check_input_grid(t_end: float, noise_dt: float) -> int:
    """The number of input samples on [0, ``t_end``] [s] ``noise_dt`` [s] apart, at most
    :data:`MAX_INPUT_SAMPLES`: ``noise_dt`` is also the integration step of a run with
    inputs (:mod:`bbtool.sim.fixed_step`, RK4 on the input grid), so a study checks it
    before any run.

    Parameters
    ----------
    t_end : float
        The end of the simulation [s].
    noise_dt : float
        Spacing of the samples, the integration step [s].

    Returns
    -------
    int
        The number of samples.
    """
    steps = float(t_end) / noise_dt
    if not steps < MAX_INPUT_SAMPLES:
        raise ParameterError(
            f"noise_dt = {noise_dt:g} s, the integration step (RK4 on the input grid), gives "
            f"more than {MAX_INPUT_SAMPLES} steps on [0, {t_end:g}] s; choose a step of at least "
            f"{t_end / MAX_INPUT_SAMPLES:g} s", parameter="noise_dt",
        )
    return int(math.ceil(steps - 1e-9)) + 1


def input_grid(t_end: float, noise_dt: float) -> np.ndarray:
    """Times of the input samples [s]: 0, noise_dt, 2 noise_dt, ... up to and past t_end
    (:func:`check_input_grid`).

    Parameters
    ----------
    t_end : float
        The end of the simulation [s].
    noise_dt : float
        Spacing of the samples [s].

    Returns
    -------
    ndarray
        The times [s].
    """
    return np.arange(check_input_grid(t_end, noise_dt)) * noise_dt


def noise_samples(seed: int, index: int, count: int, std: float, stream=()) -> np.ndarray:
    """The ``count`` noise samples of run ``index`` [m]: N(0, std^2), from (seed, index) alone
    (``stream=(ANGLE_NOISE_STREAM,)``: the angle's noise [rad], from (seed, index, 2)).

    Parameters
    ----------
    seed : int
        The study's seed.
    index : int
        The run's index.
    count : int
        Number of samples.
    std : float
        Standard deviation [m, or rad for the angle].
    stream : tuple of int
        Further words of the generator's seed.

    Returns
    -------
    ndarray, shape (count,)
        The samples.
    """
    if std == 0.0:
        return np.zeros(count)
    key = [int(seed), int(index), *stream]
    return std * np.random.default_rng(key).standard_normal(count)


class NoiseStream:
    """The noise samples of runs ``indices``, generated block by block as they are needed.

    ``rows(k0, k1)`` gives samples k0 .. k1 - 1 of every run, shape (k1 - k0, runs) [m],
    asked for in order from k0 = 0: the same numbers as :func:`noise_samples` of each
    run (one generator per run, drawn in pieces), without holding all of them.

    Parameters
    ----------
    seed : int
        The study's seed.
    indices : sequence of int
        The runs' indices.
    std : float
        Standard deviation [m, or rad for the angle].
    stream : tuple of int
        Further words of each generator's seed (as :func:`noise_samples`).
    """

    def __init__(self, seed: int, indices, std: float, stream=()) -> None:
        self.std = float(std)
        self._generators = [np.random.default_rng([int(seed), int(i), *stream])
                            for i in indices]
        self._next = 0

    #: Runs transposed at a time by :meth:`fill` (a block that stays in the cache).
    TRANSPOSE_RUNS = 128

    def rows(self, k0: int, k1: int) -> np.ndarray:
        """Samples k0 .. k1 - 1 of every run, shape (k1 - k0, runs) [m].

        Parameters
        ----------
        k0, k1 : int
            The first and one past the last sample.

        Returns
        -------
        ndarray, shape (k1 - k0, runs)
            The samples.
        """
        out = np.empty((k1 - k0, len(self._generators)))
        self.fill(k0, k1, out)
        return out

    def fill(self, k0: int, k1: int, out: np.ndarray) -> None:
        """:meth:`rows` written into ``out`` (shape (k1 - k0, runs), any strides).

        Parameters
        ----------
        k0, k1 : int
            The first and one past the last sample.
        out : ndarray, shape (k1 - k0, runs)
            The result.
        """
        if k0 != self._next:
            raise ParameterError(
                f"noise rows are drawn in order: expected row {self._next}, got {k0}"
            )
        block = np.empty((len(self._generators), k1 - k0))  # one generator per row
        for generator, row in zip(self._generators, block, strict=True):
            generator.standard_normal(out=row)
        self._next = k1
        block *= self.std
        step = self.TRANSPOSE_RUNS
        for i in range(0, block.shape[0], step):  # the transpose, piece by piece
            out[:, i : i + step] = block[i : i + step].T


def disturbance_samples(rig: Rig, times: np.ndarray) -> np.ndarray:
    """The torque disturbance [N m] on the input grid: ``tau_dist`` from ``tau_dist_time`` on."""
    return np.where(times >= rig.tau_dist_time, rig.tau_dist, 0.0)


def exogenous_inputs(rig: Rig, t_end: float, index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The input grid and the array U (rows :data:`EXOGENOUS_INPUTS`) of run ``index``.

    Parameters
    ----------
    rig : Rig
        The rig (noise and disturbance).
    t_end : float
        The end of the simulation [s].
    index : int
        The run's index (its noise).

    Returns
    -------
    tuple of (ndarray, ndarray)
        The times [s] (:func:`input_grid`) and U, shape (2, len(times)): r_noise [m] and
        tau_dist [N m].
    """
    times = input_grid(t_end, rig.noise_dt)
    U = np.stack(
        [
            noise_samples(rig.seed, index, times.size, rig.noise_std),
            disturbance_samples(rig, times),
        ]
    )
    return times, U


def rig_loop(nominal, rig: Rig, controller: str, feedback, observer=None, integral=None):
    """The closed loop of section 4.1 (``controller="state"``) or 4.2 on the rig.

    The design (nominal, ``feedback`` k(t), ``observer`` H(t)) is that of the model; the
    plant is ``rig.actual``, the controller and the observer read ``r_measured``, the
    observer takes ``tau_sat`` and the plant ``tau_applied``.  Inputs
    :data:`EXOGENOUS_INPUTS`; outputs those of the ideal loop, then :data:`RIG_OUTPUTS`.
    ``integral`` (a :class:`bbtool.design.integral.IntegralFeedback`) replaces the controller by
    the one with integral action; its state z comes last.  Returns a
    :class:`bbtool.paper.systems.ClosedLoop` whose ``design``
    (:class:`bbtool.design.loop.LoopDesign`) the batch right-hand side evaluates.

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned maneuver x*(t), tau*(t) (eqs. (8)-(9)).
    rig : Rig
        How the simulated loop differs from the design.
    controller : {"state", "output"}
        State feedback (section 4.1) or the observer-based controller (section 4.2).
    feedback : StateFeedback
        The gains k(t).
    observer : ObserverGains, optional
        The observer gains H(t) (``controller="output"``).
    integral : IntegralFeedback, optional
        Gains with integral action.

    Returns
    -------
    ClosedLoop
        The loop (:class:`bbtool.paper.systems.ClosedLoop`).


    Examples
    --------
    A rig without noise, torque limit or disturbance is the ideal loop of
    :func:`bbtool.loops.diagram.state_feedback_loop`; with a limit, the torque on the beam
    stays within it:

    >>> import numpy as np
    >>> import bbtool as bb
    >>> from bbtool.design.feedback import StateFeedback
    >>> nominal = bb.NominalTrajectory()
    >>> feedback = StateFeedback(nominal)
    >>> times, x0 = np.linspace(0, 8, 81), [0.9, 0, 0.1, 0]
    >>> ideal = bb.simulate(bb.state_feedback_loop(nominal, feedback=feedback), times, x0)
    >>> quiet = bb.simulate(rig_loop(nominal, Rig(), "state", feedback), times, x0)
    >>> float(np.abs(quiet.outputs["r"] - ideal.outputs["r"]).max())
    0.0
    >>> limited = bb.simulate(rig_loop(nominal, Rig(tau_max=0.5), "state", feedback), times, x0)
    >>> bool(np.abs(limited.outputs["tau_applied"]).max() <= 0.5)
    True
    """
    from ..base.validate import instance_of
    from ..design.loop import LoopDesign
    from ..paper.planning import NominalTrajectory
    from .diagram import loop_system

    instance_of(nominal, "nominal", NominalTrajectory, "a bbtool NominalTrajectory")
    instance_of(rig, "rig", Rig, "a bbtool Rig")
    design = LoopDesign(nominal, rig, controller, feedback, observer, integral)
    return loop_system(design, name=f"{controller}_feedback_rig")


def saturated_fraction(tau, tau_max: float | None) -> float | None:
    """Fraction of the samples at which the command |tau| exceeds ``tau_max`` (None: no limit).

    Parameters
    ----------
    tau : array_like
        The command [N m] at the samples.
    tau_max : float or None
        The limit [N m].

    Returns
    -------
    float or None
        The fraction, 0 to 1; None without a limit.
    """
    if tau_max is None:
        return None
    tau = np.asarray(tau, dtype=float)
    return float(np.mean(np.abs(tau) > tau_max)) if tau.size else 0.0


def simulate_rig_run(loop, timepts, initial_state, input_times, inputs):
    """One run of a rig loop by :func:`bbtool.sim.fixed_step.simulate_on_grid`, as a
    ``TimeResponseData`` with ``diverged``, ``diverged_at`` and ``divergence`` like
    :func:`bbtool.loops.diagram.simulate` (a diverged run cut at its divergence time).

    Parameters
    ----------
    loop : ClosedLoop
        A loop of :func:`rig_loop`.
    timepts : array_like
        Evaluation times [s].
    initial_state : array_like
        The loop's initial state (:func:`bbtool.loops.diagram.initial_state`).
    input_times : ndarray
        Times of the input samples [s].
    inputs : ndarray
        The inputs :data:`EXOGENOUS_INPUTS` at ``input_times``.

    Returns
    -------
    TimeResponseData
        The run.
    """
    import control as ct

    from ..sim.fixed_step import simulate_on_grid

    res = simulate_on_grid(
        loop, timepts, np.asarray(initial_state)[None], input_times, np.asarray(inputs).T
    )
    keep = res.time <= res.final_time[0]
    from ..sim.response import loop_response, reference_of

    resp = ct.TimeResponseData(
        res.time[keep],
        res.outputs[0][:, keep],
        None,
        None,
        output_labels=list(res.output_names),
        sysname=loop.name,
        issiso=False,
    )
    diverged = bool(res.diverged[0])
    return loop_response(
        resp,
        diverged=diverged,
        diverged_at=float(res.diverged_at[0]) if diverged else None,
        divergence=res.divergence[0],
        reference=reference_of(loop),
        window_peaks=res.window_report(0),
    )
