"""What the gain designs of sections 4.1 and 4.2 share.

k(t) of the state feedback (:class:`bbtool.design.feedback.StateFeedback`) and H(t) of the
observer (:class:`bbtool.design.observer.ObserverGains`) are both placed by one of
:data:`bbtool.design.weights.DESIGNS`: the paper's frozen-time closed forms, exact LTV placement (an
Ackermann formula on the Silverman-Meadows matrix, which needs
:func:`inverse_derivatives` and is refused by :func:`require_uniform_rank` where that
matrix loses rank), or a Riccati design of :mod:`bbtool.design.lqr`.  :class:`GainSchedule`
validates the poles and the design once, checks the quantity the design divides by
along the whole nominal, tabulates the gains (:class:`bbtool.base.schedule.Schedule`) and
refuses gains above the bound of :mod:`bbtool.design.gain_bound`.
"""

from __future__ import annotations

from math import comb

import numpy as np

from ..base.errors import ParameterError, PoleError, SingularDesignError
from ..base.poles import characteristic_coefficients, format_pole, parse_pole
from ..base.schedule import Schedule, check_nonsingular
from ..base.validate import finite_times
from ..paper.ltv import BallBeamLTV, linearization_series
from ..paper.planning import NominalTrajectory
from ..paper.silverman import uniform_rank
from .gain_bound import DEFAULT_MAX_GAIN, check_gain_bound, validate_max_gain
from .weights import DESIGNS  # the design names, defined in the light module

__all__ = ["DESIGNS", "inverse_derivatives", "require_uniform_rank", "GainSchedule"]



def inverse_derivatives(M_d: np.ndarray) -> np.ndarray:
    """Derivatives of a matrix inverse W = M^{-1} from those of M, by Leibniz on M W = I.

    W^{(j)} = -M^{-1} sum_{i=1}^{j} C(j, i) M^{(i)} W^{(j-i)}.  ``M_d`` has shape
    (K+1, ..., n, n) (M and its first K derivatives); the result has the same shape.
    The LTV Ackermann formulas need the last row of C(t)^{-1} (section 4.1) and the last
    column of O(t)^{-1} (section 4.2) with their derivatives.

    Parameters
    ----------
    M_d : ndarray
        [M, M', ..., M^(K)], shape (K+1, ..., n, n).

    Returns
    -------
    ndarray
        [W, W', ..., W^(K)], the same shape.
    """
    W = [np.linalg.inv(M_d[0])]
    for j in range(1, M_d.shape[0]):
        acc = sum(comb(j, i) * M_d[i] @ W[j - i] for i in range(1, j + 1))
        W.append(-W[0] @ acc)
    return np.stack(W)


def require_uniform_rank(model, kind: str, label: str, what: str) -> None:
    """Raise :class:`~bbtool.base.errors.SingularDesignError` where the LTV design's
    Silverman-Meadows matrix loses rank: the LTV designs divide by its determinant.

    The decision is :func:`bbtool.paper.silverman.uniform_rank` on the whole time axis (the
    matrices are constant outside [t_i - 1 s, t_f + 1 s] for a reference at rest there;
    :meth:`bbtool.paper.planning.NominalTrajectory.analysis_window`), the same function that decides
    ``bbtool rank``: a maneuver that ``rank`` calls controllable (observable) has a
    regular LTV state-feedback (observer) design, and conversely.

    Parameters
    ----------
    model : BallBeamLTV
        The system of eq. (8) along the nominal.
    kind : {"controllability", "observability"}
        Which matrix the design divides by.
    label : str
        The determinant's name, for the message.
    what : str
        The design's name, for the message.
    """
    verdict = uniform_rank(model, *model.nominal.analysis_window(), kind)
    if verdict.uniform:
        return
    times = ", ".join(f"{x:.6g}" for x in verdict.singular_times)
    raise SingularDesignError(
        f"{what} is singular: {label} vanishes at t = {verdict.singular_times[0]:.6g} s "
        f"(rank loss at t = {times} s); it must stay away from zero along the whole "
        f"nominal (try a slower maneuver, i.e. a larger t_f - t_i, or a shorter distance)"
    )


class GainSchedule:
    """What k(t) and H(t) share: validation, the singularity check and the table.

    Subclasses say which polynomial they place (``pole_label``), their two
    pole-placement designs (``_paper_gains``, ``_ltv_gains``), what each divides by (the
    paper's ``_paper_denominator``; the determinant of the Silverman-Meadows matrix of
    kind ``sm_kind`` for LTV placement; with their labels) and their Riccati design
    (``riccati_design``, the name of its function in :mod:`bbtool.design.lqr`, called
    with the nominal and the weights for ``design="lqr"``; the poles are then
    unused and ``riccati`` holds the solution).

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned motion the gains follow.
    poles : sequence of complex
        The desired poles [1/s] (unused by ``design="lqr"``).
    design : {"paper", "ltv", "lqr"}, optional
        The design (see the subclasses).
    max_gain : float, optional
        Bound on each gain's peak over its value at rest (None: the default of
        :mod:`bbtool.design.gain_bound`).
    weights : LQRWeights or KalmanWeights, optional
        The Riccati design's weights (``design="lqr"`` only).
    """

    pole_label = "poles"
    design_label = "design"
    paper_denominator_label = ""
    ltv_determinant_label = ""

    gain_names: tuple[str, ...] = ()
    riccati_design = ""

    def __init__(
        self,
        nominal: NominalTrajectory,
        poles,
        design: str = "paper",
        max_gain=None,
        weights=None,
    ) -> None:
        if design not in DESIGNS:
            raise ParameterError(f"design must be one of {', '.join(DESIGNS)}, got {design!r}")
        self._check_weights(design, weights)
        if not isinstance(nominal, NominalTrajectory):
            raise ParameterError(f"nominal must be a bbtool NominalTrajectory, got {nominal!r}")
        from ..paper.references import require_continuity

        require_continuity(nominal.reference, f"the {design} {self.design_label}")
        if isinstance(poles, str | bytes) or not hasattr(poles, "__iter__"):
            raise PoleError(f"{self.pole_label} must be a sequence of 4 numbers, got {poles!r}")
        self.max_gain = validate_max_gain(DEFAULT_MAX_GAIN if max_gain is None else max_gain)
        self.nominal = nominal
        poles = tuple(poles)  # validate first: complex(None) or complex("-1+ 1j") would raise
        self.coefficients = characteristic_coefficients(poles, 4, self.pole_label)
        self.poles = tuple(parse_pole(p) if isinstance(p, str) else complex(p) for p in poles)
        self.design = design
        self.model = BallBeamLTV(nominal)
        if design == "lqr":
            from . import lqr

            self.riccati = getattr(lqr, self.riccati_design)(nominal, weights)
            self.weights = self.riccati.weights
            self.schedule = self.riccati.schedule
            self.check_gain_bound(self.max_gain)
            return
        if design == "paper":
            check_nonsingular(
                nominal,
                lambda t: self._paper_denominator(linearization_series(nominal, t, 0)).value,
                self.paper_denominator_label,
                self.design_label,
            )
        else:
            require_uniform_rank(
                self.model, self.sm_kind, self.ltv_determinant_label, f"LTV {self.design_label}"
            )
        self.schedule = Schedule.build(self.gains, nominal.reference)
        self.check_gain_bound(self.max_gain)

    @staticmethod
    def _check_weights(design: str, weights) -> None:
        """Refuse weights given to a pole-placement design (ParameterError)."""
        if weights is not None and design != "lqr":
            raise ParameterError(
                f"weights are for design 'lqr' only (the {design} design places poles), "
                f"got design {design!r}"
            )

    def __repr__(self) -> str:
        poles = ", ".join(format_pole(p) for p in self.poles)
        return (
            f"{type(self).__name__}(poles=({poles}), design={self.design!r}, "
            f"nominal=<{self.nominal.description}>)"
        )

    def check_gain_bound(self, max_gain: float) -> None:
        """Refuse (GainBoundError) gains whose peak exceeds ``max_gain`` times their value at
        rest (see :mod:`bbtool.design.gain_bound`); applies to the schedule of any design.

        Parameters
        ----------
        max_gain : float
            The bound on the ratio of each gain's peak to its value at rest.
        """
        name = "paper's" if self.design == "paper" else self.design.upper()
        what = f"the {name} {self.design_label}"
        check_gain_bound(self.schedule, self.gain_names, max_gain, what, self.design,
                         smoother_helps=self.smoother_helps)

    @property
    def smoother_helps(self) -> bool:
        """Whether a smoother psi can lower the gains' peaks (for the bound's message)."""
        return True

    def gains(self, t) -> np.ndarray:
        """The gains (``gain_names``, m of them): shape (m,) for a scalar t, (N, m) for N times.

        Parameters
        ----------
        t : float or ndarray
            Times [s].

        Returns
        -------
        ndarray
            The gains (SI units, :data:`bbtool.design.gain_bound.GAIN_UNITS`).
        """
        t = finite_times(t)
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if self.design == "lqr":
            return self.riccati.gains(t)
        if self.design == "paper":
            g = self._frozen_gains(tt)
        else:
            g = self._ltv_gains(self.model, tt, self.coefficients)
        return g[0] if scalar else g

    def _frozen_gains(self, t: np.ndarray) -> np.ndarray:
        """The frozen-time gains of the paper's closed forms at the times ``t`` (N,), (N, 4)."""
        entries = {k: v.value for k, v in linearization_series(self.nominal, t, 0).items()}
        return np.stack(self._paper_gains(entries, self.coefficients), axis=-1)
