"""The closed-loop scenarios of Figures 4-6, and the figures of merit of a run.

The paper gives neither its initial conditions nor its observer poles ("significant
initial deviations", "reasonable initial estimation errors").  bbtool's documented
defaults, every one of which can be changed:

* Figure 4 (state feedback, poles all at -2): the ball starts 0.1 m beyond its nominal
  r*(0) and the beam tilted by 0.1 rad, x(0) = x*(0) + (0.1, 0, 0.1, 0)
  (:data:`DEFAULT_DX0`), i.e. (0.9, 0, 0.1, 0) for the paper's maneuver.
* Figures 5 and 6 (output feedback, controller poles -2, observer poles -5): the ball
  starts at x(0) = x*(0) + (0.05, 0, 0.05, 0) (:data:`DEFAULT_OUTPUT_DX0`; (0.85, 0,
  0.05, 0) for the paper's maneuver) while the observer starts on the nominal,
  x_hat(0) = x*(0): initial deviations and initial estimation errors of 0.05 m and
  0.05 rad.  (With 0.1 m and 0.1 rad of estimation error the output feedback converges
  only for some observer pole choices, e.g. -8 but not -6 or -7: its region of
  attraction is markedly smaller than that of the state feedback.)

The defaults are deviations from the nominal, so every maneuver starts the same distance
from its own nominal; a :class:`Scenario` takes either absolute initial states (``x0``,
``xhat0``) or deviations (``dx0``, ``dxhat0``).

A run has *converged* when it did not diverge (:mod:`bbtool.sim.divergence`) and its full
tracking error stays within tolerance over the final settling window
(:mod:`bbtool.base.convergence`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..base.convergence import CONVERGENCE_TOLERANCE, ERROR_QUANTITIES, TRACKING_TOLERANCE
from ..base.errors import ParameterError
from ..base.parameters import DEFAULT_SAMPLES, DEFAULT_T_END, Maneuver, PlantParameters
from ..base.poles import (
    DEFAULT_OBSERVER_POLES,
    PAPER_POLES,
    characteristic_coefficients,
    check_simulation_horizon,
    check_simulation_poles,
    refuse_poles_of_lqr,
)
from ..base.validate import STATE_UNITS, choice, count, instance_of, real_number, state_vector
from ..design.weights import DEFAULT_DISTURBANCE_POLE
from ..loops.rig import Rig

if TYPE_CHECKING:  # the numerical modules are imported on use (a light CLI start-up)
    from ..paper.planning import NominalTrajectory

__all__ = [
    "CONTROLLERS",
    "DEFAULT_X0",
    "DEFAULT_OUTPUT_X0",
    "DEFAULT_DX0",
    "DEFAULT_OUTPUT_DX0",
    "CONVERGENCE_TOLERANCE",
    "Scenario",
    "scenario_from_spec",
    "run_scenario",
    "run_summary",
]

CONTROLLERS = ("state", "output")


#: Plant initial deviation x(0) - x*(0) of Figure 4 (state feedback) [m, m/s, rad, rad/s].
DEFAULT_DX0 = (0.1, 0.0, 0.1, 0.0)

#: Plant initial deviation of Figures 5-6 (output feedback); the estimate starts at x*(0).
DEFAULT_OUTPUT_DX0 = (0.05, 0.0, 0.05, 0.0)

#: Plant initial state of Figure 4 with the paper's maneuver (x*(0) = (0.8, 0, 0, 0)).
DEFAULT_X0 = (0.9, 0.0, 0.1, 0.0)

#: Plant initial state of Figures 5-6 with the paper's maneuver.
DEFAULT_OUTPUT_X0 = (0.85, 0.0, 0.05, 0.0)

@dataclass(frozen=True)
class Scenario:
    """A complete closed-loop experiment: plant, maneuver, controller, initial conditions.

    The plant starts at ``x0`` (absolute state [m, m/s, rad, rad/s]) or at x*(0) +
    ``dx0`` (a deviation from the nominal initial state), at most one of them; with
    neither, at x*(0) + the controller's default deviation (:data:`DEFAULT_DX0` or
    :data:`DEFAULT_OUTPUT_DX0`).  The observer's estimate likewise starts at ``xhat0`` or
    x*(0) + ``dxhat0``; with neither, at x*(0).
    ``reference`` is any ball reference of :mod:`bbtool.paper.references` to track instead of
    the rest-to-rest ``maneuver`` (which then only supplies t_i for the checks).
    ``lqr_weights`` (:class:`bbtool.design.weights.LQRWeights`) and ``kalman_weights``
    (:class:`bbtool.design.weights.KalmanWeights`) are for ``design="lqr"`` only; None means the
    documented defaults.

    Parameters
    ----------
    controller : {"state", "output"}
        State feedback (section 4.1) or output feedback with the observer (section 4.2).
    plant : PlantParameters
        The design plant (SI units; default the paper's).
    maneuver : Maneuver
        The rest-to-rest maneuver of eq. (5) (default the paper's, 0.8 m to 0.3 m during
        [2, 5.5] s).
    t_end : float
        The horizon [s].
    samples : int
        Number of output times on [0, t_end].
    poles, observer_poles : tuple of 4 float
        Controller and observer poles [1/s] (defaults -2 and -5).
    design : {"paper", "ltv", "lqr"}
        The gain design.
    x0, dx0 : tuple of 4 float, optional
        The plant's initial state, absolute or as a deviation from x*(0).
    xhat0, dxhat0 : tuple of 4 float, optional
        The observer's initial estimate, absolute or as a deviation from x*(0).
    reference : Reference, optional
        A ball reference of :mod:`bbtool.paper.references` tracked instead of ``maneuver``.
    max_gain : float, optional
        The gain bound of :mod:`bbtool.design.gain_bound` (default 100).
    rig : Rig, optional
        How the simulated rig differs from the design plant.
    integral_pole : float, optional
        The extra pole [1/s] of integral action.
    lqr_weights : LQRWeights, optional
    kalman_weights : KalmanWeights, optional
        Weights of ``design="lqr"``.
    measure : tuple of str, optional
        The signals the observer reads: ``("r",)`` (the paper) or ``("r", "theta")``.
    disturbance_observer : bool, optional
        Estimate a constant torque disturbance [N m] as a fifth observer state and feed
        it forward (the sampled-data loop).
    disturbance_pole : float, optional
        The fifth observer pole [1/s].
    exact : bool, optional
        Track the exact nominal of eq. (2) instead of the approximate one of eqs. (6)-(7).

    Examples
    --------
    >>> from bbtool.studies.scenarios import Scenario, run_scenario, run_summary
    >>> scenario = Scenario("output", samples=201)     # the scenario of Figures 5-6
    >>> scenario.plant_x0, scenario.observer_xhat0      # x*(0) + (0.05, 0, 0.05, 0), x*(0)
    ((0.85..., 0.0, 0.05, 0.0), (0.8, 0.0, 0.0, 0.0))
    >>> Scenario(dx0=(0, 0, 0, 0)).starts_on_nominal
    True
    """

    controller: str = "state"
    plant: PlantParameters = field(default_factory=PlantParameters)
    maneuver: Maneuver = field(default_factory=Maneuver)
    t_end: float = DEFAULT_T_END
    samples: int = DEFAULT_SAMPLES
    poles: tuple = PAPER_POLES
    observer_poles: tuple = DEFAULT_OBSERVER_POLES
    design: str = "paper"
    x0: tuple | None = None
    xhat0: tuple | None = None
    reference: Any = None
    dx0: tuple | None = None
    dxhat0: tuple | None = None
    max_gain: float | None = None  # None: bbtool.design.gain_bound.DEFAULT_MAX_GAIN
    # How the simulated rig differs from the design (:class:`bbtool.loops.rig.Rig`); None: ideal.
    rig: Rig | None = None
    # The extra pole P [1/s] of integral action (:mod:`bbtool.design.integral`); None: none.
    integral_pole: float | None = None

    lqr_weights: object | None = None
    kalman_weights: object | None = None
    # The signals the observer reads (:mod:`bbtool.design.rig_observer`): ("r",), the paper,
    # or ("r", "theta"), the ball position and the beam angle.
    measure: tuple = ("r",)
    # Estimate a constant torque disturbance as a fifth observer state and feed it
    # forward (:mod:`bbtool.design.rig_observer`; the sampled-data loop).
    disturbance_observer: bool = False
    # The fifth observer pole, of the disturbance state [1/s] (designs paper, ltv).
    disturbance_pole: float = DEFAULT_DISTURBANCE_POLE
    # Track the exact nominal of eq. (2) (:mod:`bbtool.paper.exact_nominal`) instead of the
    # approximate one of eq. (6)-(7).
    exact: bool = False

    def __post_init__(self) -> None:
        if self.design != "lqr" and (
            self.lqr_weights is not None or self.kalman_weights is not None
        ):
            raise ParameterError(
                f"LQR and Kalman weights need design 'lqr', got design {self.design!r}"
            )
        choice(self.controller, "controller", CONTROLLERS)
        from ..design.rig_observer import check_measure

        object.__setattr__(self, "measure", check_measure(self.measure))
        if not isinstance(self.disturbance_observer, bool):
            raise ParameterError(
                f"disturbance_observer must be True or False, got {self.disturbance_observer!r}"
            )
        if self.measure != ("r",) and self.controller == "state" and not (
            self.disturbance_observer
        ):
            raise ParameterError(
                "measure r theta sets what the observer reads: it applies to output feedback "
                "or to the disturbance observer (state feedback reads the whole state)"
            )
        pole = real_number(self.disturbance_pole, "disturbance_pole")
        if not pole < 0.0:
            raise ParameterError(
                f"the disturbance observer's pole must be negative [1/s], got {pole!r}"
            )
        object.__setattr__(self, "disturbance_pole", pole)
        if self.max_gain is not None:  # checked now, not when the design is first built
            from ..design.gain_bound import validate_max_gain

            object.__setattr__(self, "max_gain", validate_max_gain(self.max_gain))
        if self.integral_pole is not None:
            object.__setattr__(self, "integral_pole", real_number(
                self.integral_pole, "integral_pole", parameter="integral_pole"))
        if self.integral_pole is not None or self._lqr_integral:
            from ..design.integral import check_integral_design

            check_integral_design(self.design, self.integral_pole, self._lqr_integral)
        for name, kind in (("plant", PlantParameters), ("maneuver", Maneuver)):
            if not isinstance(getattr(self, name), kind):
                raise ParameterError(
                    f"{name} must be a bbtool {kind.__name__}, got {getattr(self, name)!r}"
                )
        for absolute, deviation in (("x0", "dx0"), ("xhat0", "dxhat0")):
            if getattr(self, absolute) is not None and getattr(self, deviation) is not None:
                raise ParameterError(
                    f"give either {absolute} (an absolute state) or {deviation} (a deviation "
                    f"from the nominal x*(0)), not both"
                )
        object.__setattr__(self, "samples", count(self.samples, "samples", 2))
        try:
            t_end = real_number(self.t_end, "t_end")
        except ParameterError:
            t_end = math.nan
        if not t_end > self.maneuver.t_i:
            raise ParameterError(
                f"t_end must be a finite time after t_i = {self.maneuver.t_i:g} s, "
                f"got {self.t_end!r}"
            )
        object.__setattr__(self, "t_end", t_end)
        for name, label in (("poles", "controller poles"), ("observer_poles", "observer poles")):
            poles = getattr(self, name)
            if isinstance(poles, str | bytes) or not isinstance(poles, Iterable):
                raise ParameterError(f"{name} must be 4 numbers, got {poles!r}")
            poles = tuple(poles)
            characteristic_coefficients(poles, 4, label)  # PoleError for bad poles
            check_simulation_poles(poles, label)
        refuse_poles_of_lqr(self.design, self.poles, self.observer_poles)
        observed = tuple(self.observer_poles) if self.controller == "output" else ()
        check_simulation_horizon(tuple(self.poles) + observed, t_end)
        for name in ("x0", "xhat0", "dx0", "dxhat0"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(
                    self,
                    name,
                    tuple(state_vector(value, name, 4, STATE_UNITS).tolist()),
                )

    @property
    def nominal_x0(self) -> tuple:
        """x*(0), the nominal initial state [m, m/s, rad, rad/s]."""
        return tuple(float(v) for v in self.nominal().state(0.0))

    def _deviation(self, absolute, deviation, default) -> tuple:
        if absolute is not None:
            return tuple(float(a - b) for a, b in zip(absolute, self.nominal_x0, strict=True))
        return tuple(float(v) for v in (default if deviation is None else deviation))

    @property
    def initial_deviation(self) -> tuple:
        """x(0) - x*(0) of the plant."""
        default = DEFAULT_DX0 if self.controller == "state" else DEFAULT_OUTPUT_DX0
        return self._deviation(self.x0, self.dx0, default)

    @property
    def estimate_deviation(self) -> tuple:
        """x_hat(0) - x*(0) of the observer's estimate (zero unless given)."""
        return self._deviation(self.xhat0, self.dxhat0, (0.0, 0.0, 0.0, 0.0))

    @property
    def starts_on_nominal(self) -> bool:
        """True when the plant (and, for output feedback, the estimate) start at x*(0)."""
        deviations = [self.initial_deviation]
        if self.controller == "output":
            deviations.append(self.estimate_deviation)
        return not any(any(v != 0.0 for v in d) for d in deviations)

    @property
    def plant_x0(self) -> tuple:
        """x(0) of the plant [m, m/s, rad, rad/s]."""
        if self.x0 is not None:
            return tuple(float(v) for v in self.x0)
        return _shifted(self.nominal_x0, self.initial_deviation, "dx0")

    @property
    def observer_xhat0(self) -> tuple:
        """x_hat(0), the observer's initial estimate [m, m/s, rad, rad/s]."""
        if self.xhat0 is not None:
            return tuple(float(v) for v in self.xhat0)
        return _shifted(self.nominal_x0, self.estimate_deviation, "dxhat0")

    @property
    def timepts(self) -> np.ndarray:
        """The output times: ``samples`` equally spaced times on [0, t_end] [s]."""
        return np.linspace(0.0, self.t_end, self.samples)

    def nominal(self) -> NominalTrajectory:
        """The nominal the loop tracks (eqs. (5)-(7), or the exact one with ``exact``).

        Returns
        -------
        NominalTrajectory
            The nominal of the reference (or the maneuver) for the design plant.
        """
        if self.exact:
            from ..paper.exact_nominal import exact_nominal

            return exact_nominal(self.plant, self.window)
        from ..paper.planning import NominalTrajectory

        return NominalTrajectory(self.plant, self.window)

    @property
    def window(self):
        """What moves during [t_i, t_f]: the reference if one is given, else the maneuver."""
        return self.maneuver if self.reference is None else self.reference

    @property
    def _lqr_integral(self) -> bool:
        """LQR weights with a weight Q_I of the integral state (``--lqr-qi``)."""
        return getattr(self.lqr_weights, "qi", None) is not None

    @property
    def integral_action(self) -> bool:
        """Whether the controller integrates r - r* (:mod:`bbtool.design.integral`): an
        ``integral_pole`` (designs paper, ltv) or an LQR weight Q_I (design lqr)."""
        return self.integral_pole is not None or (self.design == "lqr" and self._lqr_integral)

    def integral_feedback(self, nominal: NominalTrajectory | None = None):
        """The :class:`bbtool.design.integral.IntegralFeedback` of this scenario's design (five
        gains k1..k4, k_I), or None without integral action.

        Parameters
        ----------
        nominal : NominalTrajectory, optional
            The nominal (default :meth:`nominal`).

        Returns
        -------
        IntegralFeedback or None
            The gains.
        """
        if not self.integral_action:
            return None
        from ..design.integral import IntegralFeedback

        return IntegralFeedback(
            nominal or self.nominal(), self.poles, self.integral_pole, self.design,
            self.lqr_weights if self.design == "lqr" else None, self.max_gain,
        )

    def gain_schedules(self, nominal: NominalTrajectory | None = None):
        """(StateFeedback, ObserverGains or None) of this scenario's design.

        Parameters
        ----------
        nominal : NominalTrajectory, optional
            The nominal (default :meth:`nominal`).

        Returns
        -------
        feedback : StateFeedback
            The state-feedback gains k(t).
        observer : ObserverGains or None
            The observer gains H(t) (None for state feedback).
        """
        from ..design.feedback import StateFeedback
        from ..design.observer import ObserverGains

        nominal = nominal or self.nominal()
        feedback = StateFeedback(
            nominal, self.poles, self.design, self.max_gain, self.lqr_weights
        )
        if self.controller == "state":
            return feedback, None
        observer = ObserverGains(
            nominal, self.observer_poles, self.design, self.max_gain, self.kalman_weights
        )
        return feedback, observer

    @property
    def firmware(self) -> bool:
        """Whether the scenario needs the sampled-data firmware loop (:mod:`bbtool.loops.sampled`):
        a measured angle, a disturbance observer, delay, angle noise or quantization."""
        return (self.measure != ("r",) or self.disturbance_observer
                or (self.rig is not None and self.rig.firmware))

    def require_sampled(self, sample_time) -> None:
        """ParameterError when the scenario needs the sampled-data loop but has no Ts.

        Parameters
        ----------
        sample_time : float or None
            Ts [s], or None for the continuous-time loop.
        """
        if sample_time is None and self.firmware:
            raise ParameterError(
                "measure r theta, the disturbance observer, delay, angle noise and "
                "quantization are settings of the sampled-data controller: give a sample "
                "time (sample_time)", parameter="sample_time",
            )

    def loop(self, nominal: NominalTrajectory | None = None, *, feedback=None, observer=None):
        """The interconnected closed loop of this scenario (gains built unless given).

        Parameters
        ----------
        nominal : NominalTrajectory, optional
            The nominal (default :meth:`nominal`).
        feedback : StateFeedback, optional
            The state-feedback gains, if already built.
        observer : ObserverGains, optional
            The observer gains, if already built.

        Returns
        -------
        InterconnectedSystem
            The closed loop.
        """
        from ..loops.diagram import output_feedback_loop, state_feedback_loop

        self.require_sampled(None)

        nominal = nominal or self.nominal()
        if feedback is None or (observer is None and self.controller == "output"):
            feedback, observer = self.gain_schedules(nominal)
        if self.integral_action or (self.rig is not None and not self.rig.ideal):
            from ..loops.rig import Rig, rig_loop

            integral = self.integral_feedback(nominal)
            rig = self.rig or Rig()
            return rig_loop(nominal, rig, self.controller, feedback, observer, integral)
        if self.controller == "state":
            return state_feedback_loop(nominal, feedback=feedback)
        return output_feedback_loop(nominal, feedback=feedback, observer=observer)


def scenario_from_spec(controller: str = "state", *, reference=None, design: str = "paper",
                       weights=None, **fields) -> Scenario:
    """The :class:`Scenario` of a reference and a design given by name and values.

    ``reference`` is a :class:`bbtool.paper.references.Reference`, None (the rest-to-rest
    move of ``maneuver``) or a spec, a mapping with the reference's ``"name"`` and its
    values (:func:`bbtool.paper.specs.reference_from_spec`, with the scenario's maneuver,
    plant and horizon); ``weights`` maps the weights of ``design="lqr"`` by name
    (``lqr_q``, ``lqr_r``, ``lqr_qi``, ``kalman_w``, ``kalman_v``, ``kalman_wd``:
    :func:`bbtool.design.weights.design_weights`; the missing ones take their defaults,
    and weights given to another design are refused).  ``fields`` are the other fields of
    :class:`Scenario`; None stands for a field's default.

    Parameters
    ----------
    controller : {"state", "output"}
        State feedback (section 4.1) or the observer-based controller (section 4.2).
    reference : Reference or mapping, optional
        The ball reference, or its spec (``"name"`` and values).
    design : {"paper", "ltv", "lqr"}
        The gain design.
    weights : mapping, optional
        The weights of ``design="lqr"`` by name.
    **fields
        The other fields of :class:`Scenario`.

    Returns
    -------
    Scenario
        The scenario.

    Examples
    --------
    >>> sc = scenario_from_spec("state", reference={"name": "harmonic", "period": 4.0},
    ...                         design="lqr", weights={"lqr_r": 5.0}, samples=81)
    >>> sc.reference.period, sc.lqr_weights.r, sc.lqr_weights.q
    (4.0, 5.0, (100.0, 10.0, 10.0, 1.0))
    """
    from ..design.weights import design_weights

    fields = {key: value for key, value in fields.items() if value is not None}
    if isinstance(reference, dict):
        from ..paper.specs import reference_from_spec

        spec = dict(reference)
        reference = reference_from_spec(
            spec.pop("name", "rest"), fields.get("maneuver"), plant=fields.get("plant"),
            t_end=fields.get("t_end", Scenario.t_end), **spec,
        )
    lqr, kalman = design_weights(design, observer=controller == "output", **(weights or {}))
    return Scenario(controller=controller, reference=reference, design=design,
                    lqr_weights=lqr, kalman_weights=kalman if controller == "output" else None,
                    **fields)


def _shifted(nominal_x0, deviation, name: str) -> tuple:
    from ..loops.diagram import _state_vector

    return tuple(float(v) for v in np.asarray(nominal_x0) + _state_vector(deviation, name, None))


def run_scenario(scenario: Scenario, **simulate_options):
    """Build and simulate a scenario.

    Parameters
    ----------
    scenario : Scenario
        What to run: its loop (:meth:`Scenario.loop`), on its rig if it has one, from its
        initial states, at its ``samples`` times on [0, t_end].
    **simulate_options
        Passed to :func:`bbtool.loops.diagram.simulate` (e.g. ``rtol``, ``fast``).

    Returns
    -------
    TimeResponseData
        The run of :func:`bbtool.loops.diagram.simulate`, with ``diverged``, ``diverged_at``
        and ``divergence``.

    Examples
    --------
    >>> from bbtool.studies.scenarios import Scenario, run_scenario
    >>> resp = run_scenario(Scenario("output", samples=201))
    >>> resp.outputs["r"].shape, resp.diverged
    ((201,), False)
    """
    instance_of(scenario, "scenario", Scenario, "a bbtool Scenario")
    from ..loops.diagram import initial_state, simulate

    nominal = scenario.nominal()
    loop = scenario.loop(nominal)
    x0 = initial_state(loop, nominal, scenario.plant_x0, scenario.observer_xhat0)
    rig = scenario.rig
    if rig is None or not rig.has_inputs:
        return simulate(loop, scenario.timepts, x0, **simulate_options)
    from ..loops.rig import exogenous_inputs, simulate_rig_run

    input_times, inputs = exogenous_inputs(rig, scenario.t_end)
    if rig.noise_std > 0.0:  # white noise: step by step on the input grid
        return simulate_rig_run(loop, scenario.timepts, x0, input_times, inputs)
    return simulate(
        loop, scenario.timepts, x0, inputs=inputs, input_times=input_times, **simulate_options
    )


def run_summary(resp) -> dict:
    """Figures of merit of a run (the keys of ``bbtool simulate --json``).

    ``x_final``, ``tracking_error_final`` (and ``estimation_error_final``) are taken at
    t_end or, for a diverged run, at its divergence time ``diverged_at`` (the state where it
    crossed the limit, ``resp.diverged_outputs`` of :func:`bbtool.loops.diagram.simulate`; the
    last sample if a loop cannot say).  Peaks (``max_abs_theta`` [rad], ``max_abs_tau``
    [N m]) include that point; a held signal's peak (``resp.held_peaks`` of a sampled-data
    run) is the largest of its held values.  They and the convergence verdict are
    taken from the run on its fine internal grid (``resp.fine`` of
    :func:`bbtool.loops.diagram.simulate`, else the samples of ``resp``), not from the output
    samples: :func:`bbtool.base.extrema.sampled_peak` and the settling-window criterion of
    :mod:`bbtool.base.convergence` (``convergence``: which quantity failed, by how much).

    Parameters
    ----------
    resp : TimeResponseData
        A run of :func:`run_scenario` or :func:`bbtool.loops.diagram.simulate` of a bbtool loop.

    Returns
    -------
    dict
        ``x_final``, ``tracking_error_final`` (4 entries each, SI units),
        ``max_abs_theta`` [rad], ``max_abs_tau`` [N m], ``converged`` (bool) and
        ``convergence`` (the settling-window report), and ``diverged_at`` [s] for a
        diverged run.

    Examples
    --------
    >>> from bbtool.studies.scenarios import Scenario, run_scenario, run_summary
    >>> summary = run_summary(run_scenario(Scenario("output", samples=201)))
    >>> summary["converged"], round(summary["max_abs_tau"], 2)
    (True, 1.23)
    """
    from ..base.validate import time_response

    time_response(resp)
    from ..base.convergence import convergence_report, settling_times, tracking_errors
    from ..base.extrema import sampled_peak

    out = resp.outputs
    fine = getattr(resp, "fine", None)
    fine = resp if fine is None else fine  # None: the simulator has no finer grid
    names, refs = tuple(ERROR_QUANTITIES), tuple(ERROR_QUANTITIES.values())
    # a diverged run: its end is the divergence time, where the limit was crossed
    end = getattr(resp, "diverged_outputs", None) if resp.diverged else None
    if end is None:
        end = {k: float(out[k][-1]) for k in resp.output_labels}
    x_final = [end[k] for k in names]
    error_final = [end[k] - end[r] for k, r in zip(names, refs, strict=True)]
    if resp.diverged:  # the settling window was never reached
        convergence = {
            "converged": False,
            "window": None,
            "max_abs_error": None,
            "tolerance": dict(TRACKING_TOLERANCE),
            "failed": [],
        }
    else:
        in_window = fine.time >= settling_times(fine.time[0], fine.time[-1])[0]
        errors = tracking_errors({k: fine.outputs[k][in_window] for k in (*names, *refs)})
        peaks = getattr(resp, "window_peaks", None)  # between the samples, step by step
        convergence = convergence_report(fine.time[in_window], errors, peaks=peaks)
    held = getattr(resp, "held_peaks", None) or {}  # a sampled-data run: the held values' maximum

    def peak(name: str) -> float:
        if name in held:
            return float(held[name])
        return max(sampled_peak(fine.time, fine.outputs[name])[0], abs(end[name]))

    summary = {
        "x_final": x_final,
        "tracking_error_final": error_final,
        "max_abs_theta": peak("theta"),
        "max_abs_tau": peak("tau"),
        "converged": convergence["converged"],
        "convergence": convergence,
    }
    if "r_hat" in resp.output_labels:
        hats = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")
        summary["estimation_error_final"] = [
            end[h] - end[k] for h, k in zip(hats, names, strict=True)
        ]
    if resp.diverged:
        summary["diverged_at"] = resp.diverged_at
    if "tau_applied" in resp.output_labels:  # a rig loop (bbtool.loops.rig)
        summary["max_abs_tau_applied"] = max(
            float(np.max(np.abs(out["tau_applied"]))), abs(end["tau_applied"])
        )
    return summary
