"""The fast path: an interconnected system's blocks composed directly, in signal order
(layer ``sim``).

``ct.input_output_response`` evaluates an interconnection's right-hand side by calling
*every* block's output function repeatedly until the internal signals stop changing
(``len(syslist) + 1`` sweeps at most, typically 5-7 here), then each block's update
function; and it rebuilds the outputs point by point afterwards. On the PIDSMC loop
that is ~650 us per right-hand side against ~30 us for the blocks' own functions.

This module builds, once per loop, an *evaluation plan* from the interconnection's own
wiring (``connect_map``, ``input_map``, ``output_map``) and the blocks' feed-through:

1. **Feed-through.** Which block outputs depend directly on which block inputs is found
   by probing each output function (changing one input at a time at several points).
2. **Signal order.** Blocks are sorted so that every block's output is evaluated after
   the outputs it feeds through from (a topological sort). An algebraic loop (a cycle
   through feed-through blocks) is refused.
3. **Check.** The plan's internal signals are compared with python-control's own
   fixed-point evaluation (``_compute_static_io``) at the initial state and at
   perturbed states; any disagreement refuses the loop.

Then one right-hand side is: one pass over the output functions in signal order, one
call of each update function, with the *same* functions, inputs and parameters as
python-control, so the solver sees bit-identical derivatives and the two paths give the
same trajectory (``tests/test_fast.py``). Outputs at the time points are evaluated with
each block's output function applied to all time points at once (checked against
point-by-point evaluation; a block that cannot be vectorised is evaluated per point).

Any python-control system can replace a block (``closed_loop(replace=...)``): its own
functions are called, so it is honoured. A loop the plan cannot handle (discrete-time
blocks, algebraic loops, functions that fail, disagreement with python-control) is
refused clearly: :func:`supports` returns False and warns with the reason (``simulate``
then uses ``ct.input_output_response``); :func:`simulate_fast` raises
:class:`FastPathUnsupported` (a ``ValueError``) with the reason.
"""
from __future__ import annotations

import bisect
import warnings
from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from .loops import initial_state
from .results import SimulationResult, state_scales

__all__ = ["FastPathUnsupported", "FastPathWarning", "supports", "why_unsupported",
           "simulate_fast", "plan", "Plan"]


class FastPathUnsupported(ValueError):
    """The fast path cannot simulate this system; the message says why."""


class FastPathWarning(UserWarning):
    """A loop was refused by the fast path; the reference path is used instead."""


@dataclass
class _Block:
    index: int               # position in loop.syslist
    sys: object
    name: str
    xsl: slice               # its states in the loop state vector
    ysl: slice               # its outputs in the signal vector z
    usl: slice               # its inputs in the loop's ulist
    gather: np.ndarray | None   # indices into z giving its inputs (unit single sources)
    gmat: np.ndarray | None     # or a matrix z -> inputs (general gains / sums)
    nstates: int
    noutputs: int
    outfcn: object
    updfcn: object
    feedthrough: np.ndarray = field(default=None)   # bool (noutputs, ninputs)
    direct_out: bool = False   # outfcn returns a float ndarray of shape (noutputs,)
    direct_upd: bool = False   # updfcn returns a float ndarray of shape (nstates,)


@dataclass
class Plan:
    """How the fast path evaluates one loop (built by :func:`plan`)."""

    loop: object
    blocks: list             # in loop.syslist order
    order: list              # indices into blocks, output evaluation order
    nz: int                  # len(z) = outputs + external inputs + 1 (a constant 0)
    ny: int                  # total block outputs
    nu_total: int            # total block inputs (ct's ulist)
    next_: int               # external inputs
    output_map: np.ndarray

    def describe(self) -> str:
        """The evaluation order, one block per line (for teaching and debugging)."""
        lines = []
        for k in self.order:
            b = self.blocks[k]
            ft = [self.loop.syslist[b.index].input_labels[j]
                  for j in range(b.feedthrough.shape[1]) if b.feedthrough[:, j].any()]
            lines.append(f"{b.name}: outputs {list(b.sys.output_labels)}"
                         + (f" (feed-through from {ft})" if ft else " (no feed-through)"))
        return "\n".join(lines)


# --- building the plan -----------------------------------------------------------------

def _is_plain(sys) -> bool:
    """True if python-control evaluates ``sys`` through its updfcn/outfcn only."""
    return (type(sys)._rhs is ct.NonlinearIOSystem._rhs
            and type(sys)._out is ct.NonlinearIOSystem._out)


def _functions(sys):
    """(outfcn, updfcn) with python-control's calling convention ``f(t, x, u, params)``."""
    if _is_plain(sys):
        outfcn = sys.outfcn
        if outfcn is None:
            n = sys.noutputs

            def outfcn(t, x, u, prm, n=n):
                return x[:n] if n is not None else x
        return outfcn, sys.updfcn
    # e.g. a nested interconnection: use its own (slower) methods
    return (lambda t, x, u, prm, s=sys: s._out(t, x, u),
            lambda t, x, u, prm, s=sys: s._rhs(t, x, u))


def _gather(rows: np.ndarray, zero_index: int):
    """Index vector if every input has at most one source with gain 1, else None."""
    idx = np.full(rows.shape[0], zero_index, dtype=np.intp)
    for i, row in enumerate(rows):
        nz = np.flatnonzero(row)
        if len(nz) > 1 or (len(nz) == 1 and row[nz[0]] != 1.0):
            return None
        if len(nz) == 1:
            idx[i] = nz[0]
    return idx


#: Absolute offsets [state/input units] of the probing perturbations (with 50 % relative).
_PROBE_OFFSETS = (1e-3, 0.1, 1.0)


def _probe_feedthrough(b: _Block, t, x, u, prm, rng) -> np.ndarray:
    """Which outputs of block b change when one input changes.

    Probed at the operating point and at perturbed states *and* inputs (relative 20-50 %
    plus absolute offsets of 1e-3, 0.1 and 1), each input stepped up and down by small
    and large amounts: a dependence that vanishes at one point (a closed valve, a dead
    band, choked flow) shows at another. Non-finite outputs count as no information.
    """
    ft = np.zeros((b.noutputs, len(u)), dtype=bool)
    trials = [(x, u)]
    for c in _PROBE_OFFSETS:
        for _ in range(2):
            trials.append((x + rng.standard_normal(len(x)) * (0.5 * np.abs(x) + c),
                           u + rng.standard_normal(len(u)) * (0.2 * np.abs(u) + c)))
    for xt, ub in trials:
        y0 = np.asarray(b.outfcn(t, xt.copy(), ub.copy(), prm), dtype=float).reshape(-1)
        for j in range(len(u)):
            a = abs(ub[j])
            for step in (0.1 * a + 1e-3, -(0.05 * a + 2e-3), 0.5 * a + 0.1, -(0.3 * a + 1.0)):
                up = ub.copy()
                up[j] += step
                y1 = np.asarray(b.outfcn(t, xt.copy(), up, prm), dtype=float).reshape(-1)
                ft[:, j] |= np.isfinite(y0) & np.isfinite(y1) & (y1 != y0)
    return ft


def _returns_vector(fcn, x, u, prm, n) -> bool:
    """True if fcn returns a float64 ndarray of shape (n,) (assignable without copying)."""
    try:
        with np.errstate(all="ignore"):
            r = fcn(0.0, x.copy(), u.copy(), prm)
    except Exception:  # noqa: BLE001
        return False
    return isinstance(r, np.ndarray) and r.dtype == np.float64 and r.shape == (n,)


def _topological_order(blocks, deps) -> list:
    """Order block indices so each comes after the blocks it depends on; raise on cycles."""
    order, state = [], {}

    def visit(k, stack):
        if state.get(k) == 2:
            return
        if state.get(k) == 1:
            cycle = stack[stack.index(k):] + [k]
            raise FastPathUnsupported(
                "algebraic loop (a cycle through blocks with direct feed-through): "
                + " -> ".join(blocks[i].name for i in cycle))
        state[k] = 1
        for d in sorted(deps[k]):
            visit(d, stack + [k])
        state[k] = 2
        order.append(k)

    for k in range(len(blocks)):
        visit(k, [])
    return order


def _build_plan(loop, params=None, x0=None) -> Plan:
    if not isinstance(loop, ct.InterconnectedSystem):
        raise FastPathUnsupported(f"{type(loop).__name__} is not an interconnected system "
                                  "(the fast path composes the blocks of ct.interconnect)")
    if not ct.isctime(loop, strict=True):
        raise FastPathUnsupported(f"system {loop.name!r} is not continuous-time (dt={loop.dt!r})")
    syslist = loop.syslist
    for sys in syslist:
        if not isinstance(sys, ct.NonlinearIOSystem):
            raise FastPathUnsupported(f"block {sys.name!r} is a {type(sys).__name__}, "
                                      "not an input/output system")
        if not ct.isctime(sys, strict=False) or (sys.dt not in (0, None)):
            raise FastPathUnsupported(
                f"block {sys.name!r} is discrete-time (dt={sys.dt!r}); use "
                "pfpa_blocks.sim.sampled for sampled-data loops")
        if sys.nstates is None or sys.ninputs is None or sys.noutputs is None:
            raise FastPathUnsupported(f"block {sys.name!r} has unspecified signal sizes")

    cmap = np.asarray(loop.connect_map, dtype=float)
    imap = np.asarray(loop.input_map, dtype=float)
    ny = cmap.shape[1]
    nu_total = cmap.shape[0]
    next_ = imap.shape[1]
    nz = ny + next_ + 1
    zero_index = nz - 1
    full = np.hstack([cmap, imap, np.zeros((nu_total, 1))])  # z -> every block input

    blocks = []
    xo = yo = uo = 0
    for i, sys in enumerate(syslist):
        outfcn, updfcn = _functions(sys)
        rows = full[uo:uo + sys.ninputs]
        gather = _gather(rows, zero_index)
        blocks.append(_Block(i, sys, sys.name, slice(xo, xo + sys.nstates),
                             slice(yo, yo + sys.noutputs), slice(uo, uo + sys.ninputs),
                             gather, None if gather is not None else rows.copy(),
                             sys.nstates, sys.noutputs, outfcn, updfcn))
        xo += sys.nstates
        yo += sys.noutputs
        uo += sys.ninputs

    # a realistic operating point: python-control's own fixed point at the initial state
    X0 = _default_state(loop) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
    u_ext = np.zeros(next_)
    loop._update_params(params)
    try:
        with np.errstate(all="ignore"):
            ulist, ylist = loop._compute_static_io(0.0, X0, u_ext)
    except Exception as exc:  # noqa: BLE001 - report any failure as a refusal
        raise FastPathUnsupported(f"python-control cannot evaluate the loop's signals "
                                  f"at its initial state: {exc}") from exc

    rng = np.random.default_rng(12345)
    deps = {}
    for b in blocks:
        prm = b.sys._current_params
        try:
            with np.errstate(all="ignore"):
                b.feedthrough = _probe_feedthrough(b, 0.0, X0[b.xsl], ulist[b.usl], prm, rng)
        except Exception as exc:  # noqa: BLE001
            raise FastPathUnsupported(f"block {b.name!r}: its output function failed "
                                      f"while probing feed-through: {exc!r}") from exc
        b.direct_out = _returns_vector(b.outfcn, X0[b.xsl], ulist[b.usl], prm, b.noutputs)
        b.direct_upd = b.nstates > 0 and _returns_vector(b.updfcn, X0[b.xsl], ulist[b.usl],
                                                         prm, b.nstates)
        if b.nstates == 0:
            # a memoryless block's outputs can only depend on t and its inputs: order it
            # after every block that feeds it, whatever the probes saw
            b.feedthrough |= np.any(full[b.usl, :ny] != 0, axis=1)[None, :]
        needed = np.flatnonzero(b.feedthrough.any(axis=0))
        src = set()
        for j in needed:
            row = full[b.usl.start + j, :ny]
            for col in np.flatnonzero(row):
                src.add(next(k for k, bb in enumerate(blocks) if bb.ysl.start <= col < bb.ysl.stop))
        deps[b.index] = src
    order = _topological_order(blocks, deps)
    p = Plan(loop, blocks, order, nz, ny, nu_total, next_, np.asarray(loop.output_map, float))
    _verify(p, X0, params, rng)
    return p


def _default_state(loop) -> np.ndarray:
    """A representative state for probing: the package's initial state for a
    ``closed_loop`` (it carries ``loop.pfpa``), else twice each state's typical magnitude
    (:func:`pfpa_blocks.sim.results.state_scales`: p ~ 2e5 Pa, x ~ 2 cm, ...), so that the
    physics is not probed at p = 0."""
    if hasattr(loop, "pfpa"):
        return np.asarray(initial_state(loop), dtype=float)
    return 2.0 * state_scales(loop.state_labels)


def _verify(p: Plan, X0, params, rng) -> None:
    """Compare the plan's signals and derivatives with python-control's at several points
    (the operating point and perturbed states and inputs, as in the probing)."""
    loop = p.loop
    ev = Evaluator(p)
    points = [(0.0, X0, np.zeros(p.next_))]
    for c in _PROBE_OFFSETS[:2]:
        for _ in range(3):
            points.append((float(rng.uniform(0.0, 1.0)),
                           X0 + rng.standard_normal(len(X0)) * (0.5 * np.abs(X0) + c),
                           rng.standard_normal(p.next_) * 0.1))
    checked = 0
    for t, x, u in points:
        with np.errstate(all="ignore"):
            try:
                ul_ct, yl_ct = loop._compute_static_io(t, x, u)
                d_ct = loop._rhs(t, x, u)
            except Exception:  # noqa: BLE001 - a point ct cannot evaluate proves nothing
                continue
            ul, d = ev.signals_and_rhs(t, x, u)
        checked += 1
        if not (np.allclose(ul, ul_ct, rtol=1e-12, atol=0.0, equal_nan=True)
                and np.allclose(d, d_ct, rtol=1e-12, atol=0.0, equal_nan=True)):
            bad = int(np.argmax(~np.isclose(ul, ul_ct, rtol=1e-12, atol=0.0, equal_nan=True)))
            raise FastPathUnsupported(
                "the fast evaluation disagrees with python-control's interconnection "
                f"(block input {bad}: {ul[bad]!r} vs {ul_ct[bad]!r}); a block's output "
                "probably depends on an input in a way probing did not reveal")
    if checked == 0:
        raise FastPathUnsupported("python-control could not evaluate the loop at any check "
                                  "point, so the fast evaluation could not be verified")


class Evaluator:
    """Right-hand side and signals of a plan (parameters bound at construction).

    The right-hand side is generated as straight-line Python (one statement per block,
    in signal order), which removes the loop and lookup overhead of a generic sweep.
    """

    def __init__(self, p: Plan):
        self.p = p
        self.z = z = np.zeros(p.nz)
        self.nstates = sum(b.nstates for b in p.blocks)
        env = {"np": np, "z": z, "_asv": _as_vector}
        lines = ["def rhs(t, x, u_ext):"]
        if p.next_:
            lines.append(f"    z[{p.ny}:{p.ny + p.next_}] = u_ext")
        for k in p.order:               # outputs, in evaluation order
            b = p.blocks[k]
            lines += self._eval_lines(b, k, env, "o", b.outfcn, ("C", "D"), "z", b.ysl,
                                      b.direct_out, b.noutputs)
        lines.append(f"    xdot = np.empty({self.nstates})")
        for k, b in enumerate(p.blocks):    # state derivatives
            if b.nstates:
                lines += self._eval_lines(b, k, env, "f", b.updfcn, ("A", "B"), "xdot", b.xsl,
                                          b.direct_upd, b.nstates)
        lines.append("    return xdot")
        self.source = "\n".join(lines)
        exec(compile(self.source, f"<pfpa fast rhs {p.loop.name}>", "exec"), env)
        self.rhs = env["rhs"]

    def _eval_lines(self, b, k, env, prefix, fcn, mats, dest, dest_slice, direct, width):
        """Source lines setting ``dest[dest_slice]`` to block k's output (``prefix`` "o",
        matrices C, D) or state derivative ("f", A, B): inline arithmetic for a scalar
        linear block, else a call of its function (wrapped to a vector unless direct)."""
        if _scalar_ss(b):
            M, N = (getattr(b.sys, m) for m in mats)
            return _scalar_ss_lines(b, M, N, f"{dest}[{dest_slice.start} + {{i}}]")
        env[f"{prefix}{k}"], env[f"p{k}"] = fcn, b.sys._current_params
        ub = self._ub_expr(b, k, env)
        call = f"{prefix}{k}(t, x[{b.xsl.start}:{b.xsl.stop}], {ub}, p{k})"
        wrap = call if direct else f"_asv({call}, {width})"
        return [f"    {dest}[{dest_slice.start}:{dest_slice.stop}] = {wrap}"]

    @staticmethod
    def _ub_expr(b, k, env) -> str:
        if b.gather is not None:
            env[f"g{k}"] = b.gather
            return f"z[g{k}]"
        env[f"m{k}"] = b.gmat
        return f"m{k} @ z"

    def ulist(self):
        z, out = self.z, np.empty(self.p.nu_total)
        for b in self.p.blocks:
            out[b.usl] = z[b.gather] if b.gather is not None else b.gmat @ z
        return out

    def signals_and_rhs(self, t, x, u_ext):
        d = self.rhs(t, np.asarray(x, float), np.asarray(u_ext, float))
        return self.ulist(), d


def _scalar_ss(b) -> bool:
    """A python-control ``StateSpace`` block with one state and one input (e.g. the
    first-order command filter): its ``A x + B u`` / ``C x + D u`` are products of
    scalars, so straight-line arithmetic gives bit-identical values without the matmul
    calls. Other linear blocks go through their own functions."""
    sys = b.sys
    return (type(sys) is ct.StateSpace and sys.nstates == 1 and sys.ninputs == 1
            and b.gather is not None)


def _scalar_ss_lines(b, M, N, target) -> list:
    """Statements ``target_i = M[i,0] * x + N[i,0] * u`` (repr keeps every bit)."""
    M, N = np.asarray(M, float), np.asarray(N, float)
    out = [f"    _xs = x[{b.xsl.start}]", f"    _us = z[{int(b.gather[0])}]"]
    for i in range(M.shape[0]):
        out.append(f"    {target.format(i=i)} = {float(M[i, 0])!r} * _xs + {float(N[i, 0])!r} * _us")
    return out


def _as_vector(value, n):
    return np.asarray(value, dtype=float).reshape(n)


# --- public API ------------------------------------------------------------------------

def plan(loop, params=None, x0=None) -> Plan:
    """The (cached) evaluation plan of ``loop``; raises :class:`FastPathUnsupported`.

    ``x0`` is a representative state for probing and checking (default: the package's
    initial state of a ``closed_loop``, else typical magnitudes of each state)."""
    cached = getattr(loop, "_pfpa_fast_plan", None)
    key = tuple(id(s) for s in getattr(loop, "syslist", ()))
    if cached is not None and cached[0] == key:
        if isinstance(cached[1], Exception):
            raise cached[1]
        return cached[1]
    try:
        try:
            p = _build_plan(loop, params, x0)
        except AttributeError as exc:  # a python-control internal this module reads is gone
            raise FastPathUnsupported(
                f"python-control {ct.__version__} lacks an attribute the fast path reads "
                f"({exc}); docs/architecture.md lists them") from exc
    except FastPathUnsupported as exc:
        _cache(loop, key, exc)
        raise
    _cache(loop, key, p)
    return p


def _cache(loop, key, value):
    try:
        loop._pfpa_fast_plan = (key, value)
    except AttributeError:  # pragma: no cover - objects without __dict__
        pass


def why_unsupported(loop) -> str | None:
    """None if the fast path handles ``loop``, else the reason it is refused."""
    try:
        plan(loop)
    except FastPathUnsupported as exc:
        return str(exc)
    return None


def supports(loop, warn: bool = True) -> bool:
    """True if :func:`simulate_fast` can simulate ``loop``.

    A refused interconnection issues a :class:`FastPathWarning` with the reason (unless
    ``warn=False``), so that falling back to ``ct.input_output_response`` is never silent.
    """
    reason = why_unsupported(loop)
    if reason is not None and warn and isinstance(loop, ct.InterconnectedSystem):
        warnings.warn(f"fast path refused for {getattr(loop, 'name', loop)!r}: {reason}; "
                      "using ct.input_output_response", FastPathWarning, stacklevel=2)
    return reason is None


def _input_function(T: np.ndarray, U: np.ndarray):
    """python-control's linear interpolation of the inputs (same arithmetic, cheaper)."""
    if not np.any(U):
        zero = np.zeros(U.shape[0])
        return lambda t: zero
    Tl = T.tolist()
    n = len(Tl)
    Ucols = [U[:, i] for i in range(n)]

    def ufun(t):
        idx = min(max(bisect.bisect_left(Tl, t), 1), n - 1)
        dt = (t - Tl[idx - 1]) / (Tl[idx] - Tl[idx - 1])
        return Ucols[idx - 1] * (1. - dt) + Ucols[idx] * dt
    return ufun


def rhs_function(loop, T=None, U=None, params=None):
    """The fast right-hand side ``f(t, x)`` of ``loop`` (inputs U over T, default zero)."""
    p = plan(loop)
    loop._update_params(params)
    ev = Evaluator(p)
    if T is None:
        T = np.array([0.0, 1.0])
    U = np.zeros((p.next_, len(T))) if U is None else np.asarray(U, float).reshape(p.next_, -1)
    ufun = _input_function(np.asarray(T, float), U)

    def f(t, x):
        return ev.rhs(t, x, ufun(t))
    f.evaluator = ev
    return f


def _vector_outputs(p: Plan, ev: Evaluator, T, X, Uext):
    """All block outputs and inputs at every time point (vectorised per block)."""
    N = len(T)
    Z = np.zeros((p.nz, N))
    Z[p.ny:p.ny + p.next_] = Uext
    probe = sorted({0, N // 2, N - 1, N // 3, (2 * N) // 3})
    for k in p.order:
        b = p.blocks[k]
        prm = b.sys._current_params

        def gather(Zm, b=b):
            return Zm[b.gather] if b.gather is not None else b.gmat @ Zm
        UB = gather(Z)
        Y = None
        try:
            with np.errstate(all="ignore"):
                Yv = np.asarray(b.outfcn(T, X[b.xsl], UB, prm), dtype=float)
            if Yv.shape == (b.noutputs, N):
                ok = True
                for i in probe:
                    yi = np.asarray(b.outfcn(T[i], X[b.xsl, i], UB[:, i], prm),
                                    dtype=float).reshape(-1)
                    if not np.allclose(Yv[:, i], yi, rtol=1e-9, atol=1e-300, equal_nan=True):
                        ok = False
                        break
                if ok:
                    Y = Yv
        except Exception:  # noqa: BLE001 - not vectorisable: evaluate per point below
            Y = None
        if Y is None:
            Y = np.empty((b.noutputs, N))
            with np.errstate(all="ignore"):
                for i in range(N):
                    Y[:, i] = np.asarray(b.outfcn(T[i], X[b.xsl, i], UB[:, i], prm),
                                         dtype=float).reshape(-1)
        Z[b.ysl] = Y
    ulist = np.empty((p.nu_total, N))
    for b in p.blocks:
        ulist[b.usl] = Z[b.gather] if b.gather is not None else b.gmat @ Z
    return Z[:p.ny], ulist


def simulate_fast(loop, T, U, X0, params=None, method: str = "LSODA", rtol: float = 1e-6,
                  atol=1e-6):
    """Simulate ``loop`` over the time points ``T`` with the fast path.

    Same arguments and the same solver call as ``ct.input_output_response(loop, T, U,
    X0, params=params, solve_ivp_method=method, solve_ivp_kwargs={"rtol": rtol,
    "atol": atol})``, so the result agrees with the reference path (``tests/test_fast.py``).

    Parameters
    ----------
    loop : ct.InterconnectedSystem
        A continuous-time interconnection (e.g. from :func:`pfpa_blocks.closed_loop`).
    T : array_like
        Increasing time points [s]; outputs are returned there.
    U : array_like
        External inputs, shape (ninputs, len(T)) or (len(T),) for one input.
    X0 : array_like
        Initial state.
    params : dict, optional
        Parameter overrides, as for ``ct.input_output_response``.
    method, rtol, atol
        Passed to ``scipy.integrate.solve_ivp``.

    Returns
    -------
    pfpa_blocks.sim.results.SimulationResult
        With extra attributes ``nfev`` (right-hand side evaluations), ``path = "fast"``,
        ``success`` and ``message`` (None on success).

    Raises
    ------
    FastPathUnsupported
        If the loop cannot be composed (the message says why).
    """
    p = plan(loop)
    T = np.asarray(T, dtype=float)
    if T.ndim != 1 or len(T) < 2 or not np.all(np.diff(T) > 0):
        raise ValueError("T must be an increasing 1-D array of at least 2 time points")
    U = np.asarray(U, dtype=float).reshape(p.next_, len(T)) if p.next_ else np.zeros((0, len(T)))
    X0 = np.asarray(X0, dtype=float).reshape(-1)
    if len(X0) != loop.nstates:
        raise ValueError(f"X0 has {len(X0)} values; the loop has {loop.nstates} states")
    loop._update_params(params)
    ev = Evaluator(p)
    ufun = _input_function(T, U)
    nfev = [0]

    def rhs(t, x):
        nfev[0] += 1
        return ev.rhs(t, x, ufun(t))

    with np.errstate(all="ignore"):
        soln = solve_ivp(rhs, (T[0], T[-1]), X0, t_eval=T, vectorized=False,
                         method=method, rtol=rtol, atol=atol)
        message = None if soln.success else "solve_ivp failed: " + soln.message
        t = soln.t
        Ut = np.array([ufun(ti) for ti in t]).T.reshape(p.next_, len(t)) if len(t) else U[:, :0]
        if len(t):
            Y, ulist = _vector_outputs(p, ev, t, soln.y, Ut)
            outputs = p.output_map @ np.vstack([Y, ulist])
        else:
            outputs = np.zeros((loop.noutputs, 0))
    resp = ct.TimeResponseData(
        t, outputs, soln.y, Ut, params=params, issiso=loop.issiso(),
        output_labels=loop.output_labels, input_labels=loop.input_labels,
        state_labels=loop.state_labels, sysname=loop.name,
        title="Input/output response for " + loop.name + " (fast path)",
        return_x=True, squeeze=False, success=soln.success, message=message)
    res = SimulationResult.from_response(resp, nfev=nfev[0], path="fast",
                                         success=soln.success, message=message)
    return res
