"""A loop's right-hand side on a batch of members, in place, generated from its blocks.

A batch integrator evaluates dx/dt of thousands of members at once: 32,000 times for an
8 s Monte Carlo run on the 1 ms noise grid (:mod:`bbtool.sim.fixed_step`), a few
thousand for the adaptive batch (:mod:`bbtool.sim.batch`).  Evaluated block by block
(:meth:`bbtool.sim.fused.EvaluationPlan.rhs`) each evaluation allocates a few dozen
arrays of the batch's width.  Here the loop's own equations -- the kernels of its blocks
(:class:`bbtool.paper.systems.KernelSystem`: eq. (2), the law, the observer, the
integrator, the rig's sensor and actuator, :mod:`bbtool.design.loop`) -- are run once on
*traced* values: every operation on a row of the batch is recorded, and the record
becomes straight-line code of in-place ufuncs on a few scratch rows allocated once
(:class:`InPlaceRHS`), with

* the values the blocks read at time t (nominal, gains, entries of A(t), b(t)) looked up
  once per call, at the call's scalar time, and their arithmetic done on floats;
* the plant's constants (m g, m + J_B/R^2, ...) computed once (per member for a batch of
  plants, kept as rows and compacted with the members, :meth:`InPlaceRHS.select`);
* ``numpy.sin`` and ``numpy.cos`` of a row from one tangent of the half angle,
  t = tan(theta/2), p = 2 / (1 + t^2): sin = t p, cos = p - 1 (a vectorized tangent
  instead of numpy's scalar-loop sine and cosine, about six times cheaper; within a few
  ulp of them for |theta| < pi);
* each scratch row reused as soon as its value is dead, and the derivatives written
  straight into the output rows.

The code is the loop's kernels, in their order, operation by operation: nothing is
restated, so there is nothing to check at run time (``InPlaceRHS.source`` shows it).
"""

from __future__ import annotations

import operator

import numpy as np

__all__ = ["InPlaceRHS", "in_place_rhs", "batch_rhs"]

#: Binary ufuncs with the Python operator giving the same float result (IEEE 754).
_SCALAR_OPERATORS = {
    np.add: "+", np.subtract: "-", np.multiply: "*", np.true_divide: "/",
}  # fmt: skip
_PYTHON = {np.add: operator.add, np.subtract: operator.sub, np.multiply: operator.mul,
           np.true_divide: operator.truediv}  # fmt: skip


class _Traced:
    """A value of the trace: a row of the batch (``row``) or a float known at call time."""

    __slots__ = ("tape", "name", "row", "lazy")
    __array_priority__ = 1000

    def __init__(self, tape: _Tape, name: str, row: bool, lazy=None) -> None:
        self.tape, self.name, self.row = tape, name, row
        self.lazy = lazy  # (sign, base row, offset): a row sign * base + offset not yet formed

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            return NotImplemented
        return self.tape.apply(ufunc, inputs)

    def clip(self, low, high, out=None):
        if out is not None:
            return NotImplemented
        return self.tape.clip(self, low, high)

    def __neg__(self):
        return self.tape.apply(np.negative, (self,))


def _operators(ufunc):
    """``a op b`` and ``b op a`` of a traced value ``a``: ``ufunc`` on the tape."""
    return (lambda self, other: self.tape.apply(ufunc, (self, other)),
            lambda self, other: self.tape.apply(ufunc, (other, self)))  # fmt: skip


for _name, _ufunc in (("add", np.add), ("sub", np.subtract), ("mul", np.multiply),
                      ("truediv", np.true_divide)):  # fmt: skip
    _forward, _reflected = _operators(_ufunc)
    setattr(_Traced, f"__{_name}__", _forward)
    setattr(_Traced, f"__r{_name}__", _reflected)


class _Lookup:
    """A table as the traced kernels see it: ``at(t)`` gives a float per column, known at
    call time (the real table is read once per call)."""

    def __init__(self, tape: _Tape, table) -> None:
        self.tape, self.table = tape, table

    def at(self, t):
        return self.tape.lookup(self.table)


class _Tape:
    """The record of a trace: scalar lines, row operations and the constants they read."""

    def __init__(self) -> None:
        self.names = 0
        self.constants: dict[str, object] = {}  # name -> float or row of the members
        self.tables: list = []  # (name, table, values)
        self.ops: list = []  # (kind, ufunc, result, operands); kind "row" or "scalar"
        self._sines: dict[str, tuple] = {}
        self._formed: dict[str, _Traced] = {}

    def _new(self, row: bool) -> _Traced:
        self.names += 1
        return _Traced(self, f"v{self.names}", row)

    def operand(self, value):
        """A traced value, or the name of a constant (a number or a row of the members)."""
        if isinstance(value, _Traced):
            if value.tape is not self:
                raise TypeError("a value of another trace")
            return value
        array = np.asarray(value, dtype=float)
        if array.ndim > 1:
            raise TypeError(f"a constant of shape {array.shape} in a traced kernel")
        name = f"c{len(self.constants)}"
        self.constants[name] = array.copy() if array.ndim else float(array)
        return name

    def lookup(self, table) -> list[_Traced]:
        for _, known, values in self.tables:
            if known is table:
                return values
        values = [self._new(False) for _ in range(np.asarray(table(0.0)).size)]
        self.tables.append((f"table{len(self.tables)}", table, values))
        return values

    def apply(self, ufunc, inputs):
        if not any(isinstance(v, _Traced) for v in inputs):
            return NotImplemented
        if ufunc in (np.sin, np.cos) and inputs[0].row:
            return self._sine(self.formed(inputs[0]))[ufunc is np.cos]
        affine = self._affine(ufunc, inputs)
        if affine is not None:
            return affine
        return self._record(ufunc, [self.formed(v) for v in inputs])

    # -- affine forms: a row's scalar offset and sign wait until the row is needed -------
    def _affine(self, ufunc, inputs):
        """``ufunc`` of rows kept as sign * base + offset (offsets and signs are floats, known
        at call time: a sum of rows, a row times or over a float, minus a float), or None."""
        if any(isinstance(v, np.ndarray) and v.ndim for v in inputs):
            return None  # a row of the members: formed as it is
        rows = [isinstance(v, _Traced) and v.row for v in inputs]
        if not any(rows):
            return None  # floats known at call time: a scalar operation
        if ufunc in (np.add, np.subtract):
            return self._sum(inputs[0], inputs[1], 1 if ufunc is np.add else -1)
        if ufunc is np.negative:
            sign, base, offset = self._form(inputs[0])
            return self._lazy(-sign, base, self._negated(offset))
        if ufunc is np.multiply and rows.count(True) == 1:
            row, k = inputs if rows[0] else inputs[::-1]
            sign, base, offset = self._form(row)
            scaled = self._record(np.multiply, [base, k if sign == 1 else self._negated(k)])
            return self._lazy(1, scaled, self._scalar(np.multiply, k, offset))
        if ufunc is np.true_divide and rows == [True, False]:
            sign, base, offset = self._form(inputs[0])
            quotient = self._record(np.true_divide, [base, inputs[1]])
            return self._lazy(sign, quotient, self._scalar(np.true_divide, offset, inputs[1]))
        return None

    def _sum(self, a, b, sign_b: int):
        """a + sign_b * b, at least one of them a row."""
        sa, ra, oa = self._form(a)
        sb, rb, ob = self._form(b)
        sb *= sign_b
        offset = self._scalar(np.add, oa, ob if sign_b == 1 else self._negated(ob))
        if ra is None or rb is None:
            return self._lazy(sa, ra, offset) if rb is None else self._lazy(sb, rb, offset)
        if sa == sb:
            return self._lazy(sa, self._record(np.add, [ra, rb]), offset)
        plus, minus = (ra, rb) if sa == 1 else (rb, ra)
        return self._lazy(1, self._record(np.subtract, [plus, minus]), offset)

    def _form(self, value):
        """(sign, base row or None, offset or None) of a value."""
        if isinstance(value, _Traced) and value.row:
            return value.lazy or (1, value, None)
        return 0, None, value

    def _lazy(self, sign: int, base, offset):
        if sign == 1 and offset is None:
            return base
        return _Traced(self, self._new(True).name, True, (sign, base, offset))

    def formed(self, value):
        """A row with its sign and offset applied (recorded once), or ``value`` itself."""
        if not isinstance(value, _Traced) or value.lazy is None:
            return value
        if value.name not in self._formed:
            sign, base, offset = value.lazy
            if offset is None:
                formed = self._record(np.negative, [base])
            elif sign == 1:
                formed = self._record(np.add, [base, offset])
            else:
                formed = self._record(np.subtract, [offset, base])
            self._formed[value.name] = formed
        return self._formed[value.name]

    def _scalar(self, ufunc, x, y):
        """x ufunc y of floats known at call time (None: no offset, for the sums)."""
        if x is None or y is None:
            return (y if x is None else x) if ufunc is np.add else None
        if isinstance(x, _Traced) or isinstance(y, _Traced):
            return self._record(ufunc, [x, y])
        return _PYTHON[ufunc](float(x), float(y))

    def _negated(self, x):
        if x is None or not isinstance(x, _Traced):
            return None if x is None else -float(x)
        return self._record(np.negative, [x])

    def _record(self, ufunc, inputs):
        operands = [self.operand(v) for v in inputs]
        row = any(isinstance(v, _Traced) and v.row for v in operands) or any(
            isinstance(v, str) and np.ndim(self.constants[v]) for v in operands
        )
        if not row and ufunc not in _SCALAR_OPERATORS and ufunc is not np.negative:
            raise TypeError(f"{ufunc.__name__} of a float known at call time")
        result = self._new(row)
        self.ops.append(("row" if row else "scalar", ufunc, result, operands))
        return result

    def clip(self, value, low, high):
        result = self._new(True)
        operands = [self.formed(value), self.operand(low), self.operand(high)]
        self.ops.append(("row", np.clip, result, operands))
        return result

    def _sine(self, theta: _Traced) -> tuple[_Traced, _Traced]:
        """(sin, cos) of a row from t = tan(theta/2), p = 2/(1 + t^2): t p and p - 1."""
        if theta.name not in self._sines:
            t = np.tan(theta * 0.5)
            p = 2.0 / (t * t + 1.0)
            self._sines[theta.name] = (t * p, p - 1.0)
        return self._sines[theta.name]


def _trace(plan, params: dict):
    """The tape of dx/dt of ``plan``'s loop, its state and input rows, and the derivatives
    (traced values or constants); None if some block has no kernel."""
    tape = _Tape()
    pieces = plan.kernel_pieces(
        params, tables=lambda sys: tuple(_Lookup(tape, table) for table in sys.tables)
    )
    if pieces is None:
        return None
    xs = [tape._new(True) for _ in range(plan.nstates)]
    us = [tape._new(True) for _ in range(plan.ninputs)]
    try:
        with np.errstate(all="ignore"):
            xdot = pieces.rates(None, list(xs), list(us))
    except (TypeError, ValueError):  # a kernel that does not only do arithmetic (or miscounts)
        return None
    if len(xdot) != plan.nstates:
        return None
    return tape, xs, us, [tape.formed(v) if isinstance(v, _Traced) else tape.operand(v)
                          for v in xdot]  # fmt: skip


def _needed(tape: _Tape, results) -> list:
    """The row and scalar operations the derivatives depend on, in order."""
    live = {v.name for v in results if isinstance(v, _Traced)}
    kept = []
    for op in reversed(tape.ops):
        if op[2].name in live:
            kept.append(op)
            live.update(v.name for v in op[3] if isinstance(v, _Traced))
    return kept[::-1]


def _ufunc_name(ufunc) -> str:
    return "clip" if ufunc is np.clip else ufunc.__name__



def _generate(tape: _Tape, xs, us, xdot):
    """The source of ``rhs(t, Y, U, out, work)`` and the number of scratch rows it needs."""
    ops = _needed(tape, xdot)
    last_use: dict[str, int] = {}
    for i, (_, _, _, operands) in enumerate(ops):
        for v in operands:
            if isinstance(v, _Traced):
                last_use[v.name] = i
    out_of = {}  # a derivative's value -> its output row (the first state it is the rate of)
    for i, v in enumerate(xdot):
        if isinstance(v, _Traced) and v.row and v.name not in out_of:
            out_of[v.name] = f"out{i}"
    names = {v.name: f"x{i}" for i, v in enumerate(xs)}
    names.update({v.name: f"u{i}" for i, v in enumerate(us)})
    lines = []
    for table_name, _, values in tape.tables:
        used = [v for v in values if any(v in op[3] for op in ops)]
        if used:
            names.update({v.name: f"s_{v.name}" for v in values})
            lines.append(f"{', '.join(names[v.name] for v in values)} = {table_name}.at(t)")
    free: list[str] = []
    count = 0
    produced = set(out_of)

    def ref(v, kind="scalar"):
        if not isinstance(v, str):
            return names[v.name]
        # a ufunc takes a number faster as a 0-d array than as a Python float
        return f"{v}_array" if kind == "row" and not np.ndim(tape.constants[v]) else v

    for i, (kind, ufunc, result, operands) in enumerate(ops):
        args = [ref(v, kind) for v in operands]
        if kind == "scalar":
            names[result.name] = f"s_{result.name}"
            if ufunc is np.negative:
                lines.append(f"{names[result.name]} = -{args[0]}")
            else:
                lines.append(f"{names[result.name]} = {args[0]} {_SCALAR_OPERATORS[ufunc]} "
                             f"{args[1]}")  # fmt: skip
            continue
        for v in operands:  # rows dead after this operation can take its result
            if (isinstance(v, _Traced) and v.row and last_use.get(v.name) == i
                    and names[v.name].startswith("w") and v.name not in produced):
                free.append(names[v.name])
        if result.name in out_of:
            target = out_of[result.name]
        elif free:
            target = free.pop()
        else:
            target, count = f"w{count}", count + 1
        names[result.name] = target
        if last_use.get(result.name) is None and result.name not in out_of:
            free.append(target)  # never read (a kernel's unused value)
        lines.append(f"{_ufunc_name(ufunc)}({', '.join(args)}, {target})")
    for i, v in enumerate(xdot):
        target = f"out{i}"
        if isinstance(v, _Traced) and names.get(v.name) == target:
            continue
        lines.append(f"{target}[...] = {ref(v)}")
    head = ["def rhs(t, Y, U, out, work):"]
    if xs:
        head.append(f"    {', '.join(f'x{i}' for i in range(len(xs)))}, = Y")
    if us:
        head.append(f"    {', '.join(f'u{i}' for i in range(len(us)))}, = U")
    head.append(f"    {', '.join(f'out{i}' for i in range(len(xdot)))}, = out")
    if count:
        head.append(f"    {', '.join(f'w{i}' for i in range(count))}, = work")
    return "\n".join(head + [f"    {line}" for line in lines] + ["    return out"]), count


class InPlaceRHS:
    """dx/dt of a loop for a batch, in place: ``rhs(t, Y, u, out)`` with Y, out of shape
    (nstates, B) and u (ninputs, B), at a scalar time t [s].

    Generated from the kernels of the loop's blocks (see the module docstring); build it
    with :func:`in_place_rhs`.  ``source`` is the generated code.

    Parameters
    ----------
    tape : object
        The recorded operations of the blocks' kernels.
    xs, us : sequence
        The tape's variables of the loop's states and inputs.
    xdot : sequence
        The tape's values of dx/dt.
    width : int
        Number of members B.
    """

    def __init__(self, tape: _Tape, xs, us, xdot, width: int) -> None:
        self.nstates, self.ninputs = len(xs), len(us)
        self.source, self._rows = _generate(tape, xs, us, xdot)
        self._namespace = {"np": np, **tape.constants}
        self._namespace.update({_ufunc_name(op[1]): op[1] for op in tape.ops})  # by name
        self._namespace.update({f"{name}_array": np.asarray(value)
                                for name, value in tape.constants.items() if not np.ndim(value)})
        self._namespace.update({name: table for name, table, _ in tape.tables})
        self._member_constants = [k for k, v in tape.constants.items() if np.ndim(v)]
        exec(compile(self.source, "<bbtool.sim.inplace>", "exec"), self._namespace)  # noqa: S102
        self._rhs = self._namespace["rhs"]
        self._work = np.empty((self._rows, width))

    def select(self, keep: np.ndarray) -> None:
        """Keep only the members ``keep`` (a boolean mask or indices of the current batch).

        Parameters
        ----------
        keep : ndarray of bool or int
            The members kept.
        """
        for name in self._member_constants:
            self._namespace[name] = self._namespace[name][keep]

    def __call__(self, t: float, Y: np.ndarray, u: np.ndarray, out: np.ndarray) -> np.ndarray:
        width = Y.shape[1]
        work = self._work
        if work.shape[1] != width:
            if work.shape[1] < width:
                self._work = work = np.empty((self._rows, width))
            work = work[:, :width]
        return self._rhs(t, Y, u, out, work)


def in_place_rhs(plan, params: dict, width: int) -> InPlaceRHS | None:
    """The :class:`InPlaceRHS` of ``plan``'s loop (:class:`bbtool.sim.fused.EvaluationPlan`)
    for ``params`` (the plant's m, R, J, J_B, g: floats, or rows of shape (B,), one plant
    per member) and ``width`` members; None if some block has no kernel.

    Parameters
    ----------
    plan : EvaluationPlan
        The loop's evaluation plan.
    params : dict
        The loop's parameters.
    width : int
        Number of members B.

    Returns
    -------
    InPlaceRHS or None
        The right-hand side, or None.
    """
    traced = _trace(plan, params)
    return None if traced is None else InPlaceRHS(*traced, width)


def batch_rhs(plan, params: dict):
    """The in-place right-hand side ``f(t, Y, out)`` of a loop without inputs and with one
    plant for all members (any batch width), or None (evaluate the plan).

    Parameters
    ----------
    plan : EvaluationPlan
        The loop's evaluation plan.
    params : dict
        The loop's parameters.

    Returns
    -------
    callable or None
        ``f(t, Y, out)``, or None.
    """
    if plan.ninputs or any(isinstance(v, np.ndarray) and v.ndim for v in params.values()):
        return None
    kernel = in_place_rhs(plan, params, 1)
    if kernel is None:
        return None
    u = np.zeros((0, 1))

    def rhs(t, Y, out):
        kernel(t, Y, u, out)

    return rhs
