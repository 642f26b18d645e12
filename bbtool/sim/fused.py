"""The fused fast path: one ``NonlinearIOSystem`` equivalent to an interconnection.

``control.interconnect`` resolves the signals of every right-hand-side evaluation by
repeated passes over all blocks until the block inputs stop changing (one pass per
level of direct feedthrough, plus one): for the loops of :mod:`bbtool.loops.diagram` every
output function runs three times per evaluation.  :func:`fuse` reads the interconnect's
connection map once, orders the blocks so that each block's inputs are computed before
it is evaluated (a topological order of the direct-feedthrough graph), and returns ONE
``control`` nonlinear system whose right-hand side calls each block's output function
once, in that order, and then each block's update function.  It has the same states,
outputs, inputs and parameters as the interconnection, and the same values: the blocks
are the same functions evaluated at the same arguments.

The evaluation (:class:`EvaluationPlan`) also accepts a batch of states: ``x`` of shape
(nstates, B) gives derivatives of shape (nstates, B), provided the blocks' functions
broadcast over a trailing axis (bbtool's blocks do; :mod:`bbtool.sim.batch` checks it).

Direct feedthrough: a block without states always has it; a ``StateSpace`` block has
it on the inputs with a nonzero column of D; a block with states and no output
function has none; a :class:`bbtool.paper.systems.KernelSystem` (every block of bbtool)
declares it; any other block with states counts as feedthrough on every input (the safe
side: it can only make an order impossible, never wrong).  Pass
``feedthrough={block_name: inputs}`` to state it instead.  :func:`fast_system` (what
:func:`bbtool.loops.diagram.simulate` uses) falls back to the interconnection when the
blocks cannot be ordered.

Kernels.  A :class:`bbtool.paper.systems.KernelSystem` carries its equations as
``block.kernel``: a function of the block's parameters (the dict its
``outfcn``/``updfcn`` receive) and its tables returning ``(output, update)``, each a
function ``f(t, x, u)`` of the time and sequences of the block's states and inputs that
returns a sequence of its outputs or state derivatives (``output`` None: the outputs are
the first states; ``update`` None: no states), bit for bit what ``outfcn``/``updfcn``
return; or None where it has no kernel for those parameters.  ``output`` also takes an
array of times (N,) with rows of shape (N,) (the samples of one run) and then gives rows.
When every block of a loop has one, the plan writes the loop's evaluation once as
straight-line Python (:class:`KernelPieces`: each block's kernel called once, on plain
values, no small arrays, slices or ``tolist`` per block, the parameters resolved once per
run); the batch right-hand side of :mod:`bbtool.sim.inplace` is traced from the same code.

Running.  ``control.input_output_response`` evaluates the outputs one sample at a time
after integrating.  :func:`simulate_fused` (what :func:`bbtool.loops.diagram.simulate`
calls) integrates the states with ``control.input_output_response`` (the same steps and
states, bit for bit), and then evaluates the outputs at all samples at once
(:meth:`EvaluationPlan.sample_outputs`), with the same values.

For the loop of Figure 4 one right-hand side costs about 1.15 times a hand-written
plain-float one (3.9 us against 3.4 us on the shared 2-core machine; about 56 us
interconnected); see ``benchmarks/run.py`` for whole simulations.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable, Mapping

import control as ct
import numpy as np

from ..base.errors import BBToolError
from ..paper.systems import KernelSystem

__all__ = [
    "AlgebraicLoopError",
    "EvaluationPlan",
    "FusedSystem",
    "fuse",
    "fused",
    "fast_system",
    "simulate_fused",
    "joined_inputs",
]


class AlgebraicLoopError(BBToolError):
    """The blocks cannot be ordered: their direct feedthrough forms a cycle."""


def _known_feedthrough(sys, dynamic: bool) -> np.ndarray:
    """Which inputs of a block reach its outputs directly (bool per input), as far as its
    kind says: all for a static block, none without an output function, the nonzero
    columns of D for a ``StateSpace``, as declared by a
    :class:`bbtool.paper.systems.KernelSystem`; all for any other block (the safe side)."""
    n_in = sys.ninputs
    if n_in == 0 or (dynamic and sys.outfcn is None):
        return np.zeros(n_in, dtype=bool)
    if not dynamic:
        return np.ones(n_in, dtype=bool)
    if isinstance(sys, KernelSystem) and sys.feedthrough is not None:
        if isinstance(sys.feedthrough, bool):
            return np.full(n_in, sys.feedthrough)
        return np.array([label in sys.feedthrough for label in sys.input_labels])
    if isinstance(sys, ct.StateSpace) and not isinstance(sys, ct.InterconnectedSystem):
        return np.any(np.asarray(sys.D) != 0, axis=0)
    return np.ones(n_in, dtype=bool)


def _gather(rows: np.ndarray, external: np.ndarray) -> range | list[int] | None:
    """Which signals form a block's inputs, when they are a plain selection of them: the
    indices (a range where they follow each other), or None for the general linear
    combination (gains, sums, external inputs)."""
    if rows.shape[0] == 0:
        return range(0)
    if np.any(external != 0):
        return None
    nonzero = rows != 0
    if not np.all(nonzero.sum(axis=1) == 1):
        return None
    index = np.argmax(nonzero, axis=1)
    if not np.all(rows[np.arange(rows.shape[0]), index] == 1.0):
        return None
    if np.all(np.diff(index) == 1):
        return range(int(index[0]), int(index[-1]) + 1)
    return index.tolist()


def _store(target: np.ndarray, where: slice, value, batch: bool) -> None:
    """``target[where] = value``, a block's outputs or derivatives in whatever shape its
    function returned them (a batch's: (n,), (n, B) or any shape with n * B entries)."""
    if batch:
        value = np.asarray(value, dtype=float)
        n = where.stop - where.start
        target[where] = value[:, None] if value.ndim == 1 else value.reshape(n, -1)
        return
    try:
        target[where] = value
    except ValueError:
        target[where] = np.asarray(value, dtype=float).reshape(-1)


class KernelPieces:
    """The evaluation of a loop by its blocks' kernels: straight-line code on plain values.

    ``copies``: (states, signals) of the blocks whose outputs are their first states (they
    need no inputs, so they come first); ``outputs``: (kernel, states, gather, signals) of
    the other blocks in evaluation order; ``updates``: (kernel, states, gather) of the blocks
    with states.  A gather selects from the signals followed by the loop's external inputs.
    From them one function body is written (``source``), each block's kernel called once
    on the values it reads: ``signals(t, xs, us)`` returns the list of the signals followed
    by the inputs ``us``, ``rates(t, xs, us)`` the list dx/dt, for the states ``xs``.  The
    values may be floats (one state), rows of samples of one run, or the traced rows of
    :mod:`bbtool.sim.inplace` (a batch): the kernels are plain arithmetic.  A kernel that
    returns the wrong number of values raises ``ValueError``.
    """

    __slots__ = ("signals", "rates", "source")

    def __init__(self, copies, outputs, updates, nsignals: int, nstates: int,
                 ninputs: int) -> None:  # fmt: skip
        names = [f"s{i}" for i in range(nsignals)] + [f"u{j}" for j in range(ninputs)]
        known = set(range(nsignals, nsignals + ninputs))

        def read(where) -> str:  # a signal not computed yet is 0, as in the first pass
            return "".join(f"{names[i] if i in known else '0.0'}, " for i in where)

        def states(where: slice, prefix: str = "x") -> str:
            return "".join(f"{prefix}{i}, " for i in range(where.start, where.stop))

        def call(name: str, where: slice, gather) -> str:
            return f"{name}(t, ({states(where)}), ({read(gather)}))"

        def assign(where: slice, value: str) -> str:
            known.update(range(where.start, where.stop))
            targets = "".join(f"{names[i]}, " for i in range(where.start, where.stop))
            return f"    {targets}= {value}"

        body = [f"    {states(slice(0, nstates))}= xs"] if nstates else []
        body += [f"    {states(slice(0, ninputs), 'u')}= us"] if ninputs else []
        scope: dict = {}
        for first, where in copies:  # the states themselves
            for i, j in zip(range(where.start, where.stop), range(first.start, first.stop),
                            strict=True):  # fmt: skip
                names[i] = f"x{j}"
            known.update(range(where.start, where.stop))
        for k, (output, block_states, gather, where) in enumerate(outputs):
            scope[f"out{k}"] = output
            body.append(assign(where, call(f"out{k}", block_states, gather)))
        rates = []
        for k, (update, block_states, gather) in enumerate(updates):
            scope[f"update{k}"] = update
            value = call(f"update{k}", block_states, gather)
            rates.append(f"    {states(block_states, 'd')}= {value}")
        self.source = "\n".join([
            "def signals(t, xs, us):", *body, f"    return [{', '.join(names)}]", "",
            "def rates(t, xs, us):", *body, *rates,
            f"    return [{states(slice(0, nstates), 'd')}]", "",
        ])  # fmt: skip
        exec(compile(self.source, "<fused loop>", "exec"), scope)  # noqa: S102 - our own code
        self.signals, self.rates = scope["signals"], scope["rates"]


class _Block:
    """One block of the plan: where its states, inputs and outputs live."""

    __slots__ = (
        "sys",
        "name",
        "position",
        "states",
        "outputs",
        "inputs",
        "rows",
        "external",
        "gather",
        "kernel_gather",
        "dynamic",
        "outfcn",
        "updfcn",
    )

    def __init__(self, loop, position: int) -> None:
        sys = loop.syslist[position]
        self.sys, self.position = sys, position
        self.name = sys.name
        s0 = loop.state_offset[position]
        i0 = loop.input_offset[position]
        o0 = loop.output_offset[position]
        self.states = slice(s0, s0 + sys.nstates)
        self.outputs = slice(o0, o0 + sys.noutputs)
        self.inputs = slice(i0, i0 + sys.ninputs)
        self.rows = loop.connect_map[self.inputs]
        self.external = loop.input_map[self.inputs]
        gather = _gather(self.rows, self.external)  # (a slice: a view of the signals)
        self.gather = slice(gather.start, gather.stop) if isinstance(gather, range) else gather
        # the kernels read the list of the signals followed by the external inputs
        both = np.hstack([self.rows, self.external])
        self.kernel_gather = _gather(both, np.zeros((both.shape[0], 1)))
        self.dynamic = sys.nstates > 0
        self.outfcn = sys.outfcn
        self.updfcn = sys.updfcn


class EvaluationPlan:
    """How to evaluate an interconnection in one pass: the blocks in dependency order.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        Blocks joined by :func:`control.interconnect` without algebraic loops.
    feedthrough : mapping, optional
        ``{block_name: input names}`` (or ``True``/``False`` for all or none of its
        inputs) overriding the detection of direct feedthrough for those blocks.

    Raises
    ------
    AlgebraicLoopError
        If the direct-feedthrough graph has a cycle.
    """

    def __init__(self, loop, feedthrough: Mapping[str, Iterable[str] | bool] | None = None):
        if not isinstance(loop, ct.InterconnectedSystem):
            raise TypeError(f"fuse needs a control.InterconnectedSystem, got {type(loop).__name__}")
        self.loop = loop
        self.nstates, self.ninputs = loop.nstates, loop.ninputs
        self.nsignals = loop.connect_map.shape[1]
        blocks = [_Block(loop, k) for k in range(len(loop.syslist))]
        feedthrough = dict(feedthrough or {})
        unknown = set(feedthrough) - {b.name for b in blocks}
        if unknown:
            raise ValueError(f"feedthrough names unknown blocks: {', '.join(sorted(unknown))}")

        # Block b needs block a first when an input of b with direct feedthrough is driven
        # by an output of a.
        needs: list[set[int]] = []
        for b in blocks:
            direct = self._feedthrough(b, feedthrough.get(b.name))
            sources = np.any(b.rows[direct] != 0, axis=0)
            needs.append({a.position for a in blocks if np.any(sources[a.outputs])})
        order: list[_Block] = []
        done: set[int] = set()
        while len(order) < len(blocks):
            ready = [b for b in blocks if b.position not in done and needs[b.position] <= done]
            if not ready:
                left = [b.name for b in blocks if b.position not in done]
                raise AlgebraicLoopError(
                    f"cannot order the blocks {', '.join(left)}: their direct feedthrough forms "
                    f"an algebraic loop (if a block's output does not in fact depend on some "
                    f"input, say so with feedthrough={{name: inputs}})"
                )
            order.extend(ready)
            done.update(b.position for b in ready)
        self.order = tuple(order)
        self.order_names = tuple(b.name for b in order)

        out_gather = _gather(loop.output_map[:, : self.nsignals], np.zeros((loop.noutputs, 1)))
        if np.any(loop.output_map[:, self.nsignals :] != 0):
            out_gather = None
        self._output_gather = out_gather
        self._params_seen: dict | None = None
        self._local: list[dict] = []
        # The kernels (see the module docstring), bound to the parameters of a run.
        self._kernel_ready = all(
            b.kernel_gather is not None and isinstance(b.sys, KernelSystem) for b in order
        )
        self._bound_params: dict | None = None
        self._bound = None
        self._states_only = None

    def _feedthrough(self, block: _Block, declared) -> np.ndarray:
        sys = block.sys
        if declared is not None:
            if declared is True or declared is False:
                return np.full(sys.ninputs, bool(declared))
            names = set(declared)
            unknown = names - set(sys.input_labels)
            if unknown:
                raise ValueError(f"block {block.name!r} has no inputs {sorted(unknown)}")
            return np.array([label in names for label in sys.input_labels], dtype=bool)
        return _known_feedthrough(sys, block.dynamic)

    # -- parameters -------------------------------------------------------------------
    def _locals(self, params: dict) -> list[dict]:
        """Per-block parameters, as InterconnectedSystem._update_params makes them."""
        if params is not self._params_seen:
            self._local = [{**b.sys.params, **params} for b in self.order]
            self._params_seen = params
        return self._local

    def kernel_pieces(self, params: dict, tables=None) -> KernelPieces | None:
        """The blocks' kernels for ``params`` (``KernelPieces``), or None: some block has
        no kernel (for these parameters).  ``tables(block)`` gives the tables a block's
        kernel reads (default: its own, ``block.tables``).

        Parameters
        ----------
        params : dict
            The loop's parameters.
        tables : callable, optional
            ``tables(block)``: the tables a block's kernel reads.

        Returns
        -------
        KernelPieces or None
            The kernels, or None.
        """
        if not self._kernel_ready:
            return None
        local = self._locals(params)
        copies, outputs, updates = [], [], []
        for k, b in enumerate(self.order):
            pair = b.sys.kernel(local[k], b.sys.tables if tables is None else tables(b.sys))
            if pair is None or (b.dynamic and pair[1] is None):
                return None
            output, update = pair
            get = b.kernel_gather
            if output is None:
                first = b.states.start
                copies.append((slice(first, first + b.sys.noutputs), b.outputs))
            else:
                outputs.append((output, b.states, get, b.outputs))
            if b.dynamic:
                updates.append((update, b.states, get))
        return KernelPieces(copies, outputs, updates, self.nsignals, self.nstates, self.ninputs)

    def _bind(self, params: dict) -> KernelPieces | None:
        """:meth:`kernel_pieces` for the floats of one run (None for per-member parameters)."""
        if params is self._bound_params:
            return self._bound
        per_member = any(isinstance(v, np.ndarray) and v.ndim for v in params.values())
        bound = None if per_member else self.kernel_pieces(params)
        self._bound_params, self._bound = params, bound
        return bound

    # -- evaluation -------------------------------------------------------------------
    def _inputs(self, b: _Block, sig: np.ndarray, u: np.ndarray) -> np.ndarray:
        g = b.gather
        if g is not None:
            return sig[g]
        ext = b.external @ u  # u of shape (ninputs,) or, for a batch, (ninputs, B)
        return b.rows @ sig + (ext[:, None] if sig.ndim > ext.ndim else ext)

    def _evaluate(self, t, x, u, params: dict, rates: bool) -> np.ndarray:
        """dx/dt (``rates``) or the signal vector: each block evaluated once, in order.

        One state by the kernels (:class:`KernelPieces`) where every block has one; else,
        and for a batch (``x`` of shape (nstates, B)), by the blocks' own functions.
        """
        if x.ndim == 1 and self._kernel_ready:
            kernels = self._bound if params is self._bound_params else self._bind(params)
            if kernels is not None:
                try:
                    if rates:
                        return np.array(kernels.rates(t, x.tolist(), u.tolist()))
                    return np.array(kernels.signals(t, x.tolist(), u.tolist())[: self.nsignals])
                except ValueError:  # a kernel gave the wrong number of values: the blocks decide
                    pass
        local = self._locals(params)
        batch = x.ndim == 2
        sig = np.zeros((self.nsignals, *x.shape[1:]))
        for k, b in enumerate(self.order):
            if b.outfcn is None:
                y = x[b.states][: b.sys.noutputs]
            else:
                y = b.outfcn(t, x[b.states], self._inputs(b, sig, u), local[k])
            _store(sig, b.outputs, y, batch)
        if not rates:
            return sig
        xdot = np.empty(x.shape)
        for k, b in enumerate(self.order):
            if b.dynamic:
                f = b.updfcn(t, x[b.states], self._inputs(b, sig, u), local[k])
                _store(xdot, b.states, f, batch)
        return xdot

    def signals(self, t, x, u, params: dict) -> np.ndarray:
        """All block outputs (the signal vector), each block evaluated once, in order.

        ``x`` of shape (nstates,) or (nstates, B); the signal vector has the same trailing
        shape.  An input that a block does not feed through directly may not be known yet
        when that block is evaluated; it is passed as 0, as in python-control's first pass.

        Parameters
        ----------
        t, x, u, params
            As for :meth:`rhs`.

        Returns
        -------
        ndarray
            The signal vector, shape (nsignals,) or (nsignals, B).
        """
        return self._evaluate(t, x, u, params, rates=False)

    def rhs(self, t, x, u, params: dict) -> np.ndarray:
        """dx/dt of the whole loop, shape like ``x``.

        Parameters
        ----------
        t : float or ndarray
            Time [s].
        x : ndarray, shape (nstates,) or (nstates, B)
            The loop's states.
        u : ndarray
            The loop's external inputs.
        params : dict
            The loop's parameters.

        Returns
        -------
        ndarray
            dx/dt, shaped like ``x``.
        """
        return self._evaluate(t, x, u, params, rates=True)

    def output(self, t, x, u, params: dict) -> np.ndarray:
        """The loop's outputs, shape (noutputs,) or (noutputs, B).

        Parameters
        ----------
        t, x, u, params
            As for :meth:`rhs`.

        Returns
        -------
        ndarray
            The outputs, in the loop's output units.
        """
        sig = self._evaluate(t, x, u, params, rates=False)
        if self._output_gather is not None:
            return sig[self._output_gather]
        blocks = sorted(self.order, key=lambda b: b.position)
        ulist = [self._inputs(b, sig, u) for b in blocks]
        return self.loop.output_map @ np.concatenate([sig, *ulist], axis=0)

    def sample_outputs(self, t, x, u, params: dict) -> np.ndarray:
        """The outputs at all N samples of one run at once, shape (noutputs, N).

        ``t`` of shape (N,), ``x`` (nstates, N), ``u`` (ninputs, N).  Column n is bit for
        bit ``output(t[n], x[:, n], u[:, n], params)``, what ``control.input_output_response``
        computes sample by sample: the kernels are evaluated on rows of samples, or, for
        blocks without kernels, the samples are evaluated one at a time.

        Parameters
        ----------
        t : ndarray, shape (N,)
            Sample times [s].
        x : ndarray, shape (nstates, N)
            The states at the samples.
        u : ndarray, shape (ninputs, N)
            The inputs at the samples.
        params : dict
            The loop's parameters.

        Returns
        -------
        ndarray, shape (noutputs, N)
            The outputs at the samples.
        """
        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float).reshape(self.nstates, t.size)
        u = np.asarray(u, dtype=float).reshape(self.ninputs, t.size)
        kernels = self._bind(params) if self._output_gather is not None else None
        y = np.empty((self.loop.noutputs, t.size))
        try:
            rows = None if kernels is None else kernels.signals(t, list(x), list(u))
        except ValueError:
            rows = None
        if rows is None:  # one sample at a time
            for n in range(t.size):
                y[:, n] = self.output(t[n], x[:, n], u[:, n], params)
            return y
        for i, j in enumerate(self._output_gather):
            y[i] = rows[j]
        return y

    def states_only(self) -> ct.NonlinearIOSystem:
        """The loop's dynamics as a ``control`` system without outputs (its response holds
        the states and inputs, for :meth:`sample_outputs`).

        Returns
        -------
        control.NonlinearIOSystem
            The loop's states and inputs, no outputs.
        """
        if self._states_only is None:
            loop = self.loop
            self._states_only = ct.nlsys(
                self.rhs,
                None,
                inputs=list(loop.input_labels),
                states=list(loop.state_labels),
                outputs=0,
                params=dict(loop.params),
                name=f"{loop.name}_states",
            )
        return self._states_only


class FusedSystem(ct.NonlinearIOSystem):
    """The ``control.NonlinearIOSystem`` of an :class:`EvaluationPlan`: its right-hand side
    and outputs are the plan's; same signals, states and ``params`` as the plan's loop.

    Attributes
    ----------
    plan : EvaluationPlan
        How the loop's blocks are evaluated (``plan.order_names``: in which order).
    beam_length : float or None
        The loop's beam half-length [m] (of a :class:`bbtool.paper.systems.ClosedLoop`),
        else None.
    """

    plan: EvaluationPlan
    beam_length: float | None

    def __init__(self, plan: EvaluationPlan, *, name: str) -> None:
        loop = plan.loop
        super().__init__(
            plan.rhs,
            plan.output,
            inputs=list(loop.input_labels),
            outputs=list(loop.output_labels),
            states=list(loop.state_labels),
            params=dict(loop.params),
            name=name,
        )
        self.plan = plan
        self.beam_length = getattr(loop, "beam_length", None)


def fuse(loop, *, feedthrough=None, name: str | None = None) -> FusedSystem:
    """One ``control.NonlinearIOSystem`` equivalent to an interconnection, evaluated in one pass.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        E.g. :func:`bbtool.loops.diagram.state_feedback_loop`; any interconnection of IO
        systems without algebraic loops.
    feedthrough : mapping, optional
        See :class:`EvaluationPlan`.
    name : str, optional
        Default ``loop.name`` (so responses are labelled as the loop's would be).

    Returns
    -------
    FusedSystem
        A ``control.NonlinearIOSystem`` with the same state, input and output names and
        the same ``params`` as ``loop``; simulate it with
        ``control.input_output_response`` like the loop itself.  Its
        :class:`EvaluationPlan` is ``plan`` (``plan.order_names`` shows the evaluation
        order).
    """
    return FusedSystem(EvaluationPlan(loop, feedthrough), name=name or loop.name)


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def fused(loop) -> ct.NonlinearIOSystem:
    """:func:`fuse` of ``loop``, built once per loop object and then reused.

    Parameters
    ----------
    loop : InterconnectedSystem
        The interconnection.

    Returns
    -------
    NonlinearIOSystem
        The fused system (cached on ``loop``).
    """
    system = _CACHE.get(loop)
    if system is None:
        system = _CACHE[loop] = fuse(loop)
    return system


def fast_system(loop):
    """The fastest system equivalent to ``loop``: the cached :func:`fuse` of an
    interconnection; ``loop`` itself if it is no interconnection or its blocks cannot be
    ordered (an algebraic loop, or one that only the blocks of unknown feedthrough make).

    Parameters
    ----------
    loop : NonlinearIOSystem
        The loop to simulate.

    Returns
    -------
    NonlinearIOSystem
        :func:`fused` of ``loop``, or ``loop``.
    """
    if not isinstance(loop, ct.InterconnectedSystem):
        return loop
    try:
        return fused(loop)
    except AlgebraicLoopError:
        return loop


def simulate_fused(
    system,
    timepts=None,
    inputs=0.0,
    initial_state=0.0,
    *,
    params: dict | None = None,
    transpose: bool = False,
    return_states: bool = False,
    squeeze=None,
    **kwargs,
) -> ct.TimeResponseData:
    """``control.input_output_response``, with the outputs of a fused system vectorized.

    For a system made by :func:`fuse`, the states are integrated by
    ``control.input_output_response`` (same solver, same steps, same states) and the
    outputs are then evaluated at all samples at once by
    :meth:`EvaluationPlan.sample_outputs`: the same values as the sample-by-sample loop
    of ``control.input_output_response``, bit for bit.  Any other system goes to
    ``control.input_output_response`` unchanged.  Arguments as there.

    Parameters
    ----------
    system : NonlinearIOSystem
        The system simulated, fused or not.
    timepts : array_like
        Evaluation times [s].
    inputs : float or array_like
        The system's inputs at ``timepts``.
    initial_state : float or array_like
        The initial state.
    params : dict, optional
        The system's parameters.
    transpose, return_states, squeeze
        As ``control.input_output_response``.
    **kwargs
        Passed to ``control.input_output_response`` (e.g. ``solve_ivp_method``).

    Returns
    -------
    TimeResponseData
        The response, as ``control.input_output_response`` returns it.
    """
    if not isinstance(system, FusedSystem):
        return ct.input_output_response(
            system, timepts, inputs, initial_state, params=params, transpose=transpose,
            return_states=return_states, squeeze=squeeze, **kwargs,
        )  # fmt: skip
    plan = system.plan
    merged = {**system.params, **(params or {})}  # what the system's own run would use
    run = ct.input_output_response(
        plan.states_only(), timepts, inputs, initial_state, params=merged, **kwargs
    )
    outputs = plan.sample_outputs(run.t, run.x, run.u, merged)
    return ct.TimeResponseData(
        run.t, outputs, run.x, run.u, params=params, issiso=system.issiso(),
        output_labels=system.output_labels, input_labels=system.input_labels,
        state_labels=system.state_labels, sysname=system.name,
        title="Input/output response for " + system.name, transpose=transpose,
        return_x=return_states, squeeze=squeeze, success=run.success, message=run.message,
    )  # fmt: skip


def joined_inputs(timepts: np.ndarray, inputs: np.ndarray, times) -> np.ndarray:
    """The inputs at ``times``: the columns of ``inputs`` at ``timepts`` joined linearly, by
    the arithmetic of ``control.input_output_response`` (which a run applies).

    Parameters
    ----------
    timepts : ndarray, shape (N,)
        The times of the columns [s], increasing.
    inputs : ndarray, shape (ninputs, N)
        The inputs there.
    times : ndarray, shape (K,)
        Where they are wanted [s].

    Returns
    -------
    ndarray, shape (ninputs, K)
        The inputs at ``times``.
    """
    i = np.clip(np.searchsorted(timepts, times, side="left"), 1, timepts.size - 1)
    dt = (times - timepts[i - 1]) / (timepts[i] - timepts[i - 1])
    return inputs[:, i - 1] * (1.0 - dt) + inputs[:, i] * dt

