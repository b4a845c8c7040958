"""Operating points and linear models of the valve + actuator along the stroke
(layer ``control``).

At rest at a position x with the valve closed (u = 0) the chamber holds the pressure
``p_eq(x)`` that balances the spring. About that point the plant

    u --> valve (mdot) --> plant (x, v, p)

is linearised two independent ways, which a test holds together:

* **analytically** (:func:`analytic_jacobian`), from the derivatives of the physics
  functions of :mod:`pfpa_blocks.model.physics` (no equation is written a second time);
* **numerically** with ``ct.linearize`` on the package's own interconnected blocks
  (:func:`numeric_jacobian`), with a finite-difference step chosen *per state and
  input* from its physical scale (``ct.linearize`` takes one absolute ``eps`` for all
  columns: the default 1e-6 is 1e-11 of a pressure in pascals and drowns in round-off,
  so each column comes from its own call).

The valve's flow is not differentiable at u = 0: filling uses ``Psi(P_tank, P)``,
venting ``Psi(P, P_atm)``, and at mid-stroke the fill gain is about 2.2 times the vent
gain. Every model here therefore takes ``branch``:

* ``"fill"``  -- the right derivative (what ``ct.linearize`` with its default
  ``eps = +1e-6`` returns: a forward difference lands on the fill side);
* ``"vent"``  -- the left derivative (``ct.linearize`` with a negative ``eps``);
* ``"average"`` -- the mean of the two, a describing-function-like compromise for a
  command that swings both ways.

Only the valve column of B depends on the branch; A does not (at u = 0 the aperture is
zero, so the flow's pressure derivative vanishes). With the valve closed the air mass is
conserved, so A has an exact zero eigenvalue: from valve command to position the plant
is an integrator times a second-order lag (an over-damped mechanical/pneumatic pair).

Units: SI (m, m/s, Pa absolute, s); the command u is normalised to the valve aperture.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..model import blocks, physics
from ..model.params import PlantParams

#: Positions [mm] at which the stroke analysis is reported: from near the bottom of the
#: paper's trajectory (4.4 mm) through mid-stroke to near its top (21 mm).
STROKE_POSITIONS_MM = (4.4, 8.0, 12.7, 17.0, 21.0)
#: Mid-stroke [m]: the paper's trajectory offset, where the PID is designed.
MID_STROKE = 12.7e-3
#: The branches of the valve's non-differentiable flow at u = 0.
BRANCHES = ("fill", "vent", "average")
#: Names of the linear models' states, inputs and outputs (those of the blocks).
STATES = ("plant_x", "plant_v", "plant_p")
INPUTS = ("u", "f_load")
OUTPUTS = ("x", "v", "p")
#: Physical scale of each state and input, used to choose the finite-difference step.
STATE_SCALES = (1e-2, 1e-1, 1e5)   # m, m/s, Pa
INPUT_SCALES = (1.0, 1.0)          # -, N
#: Default relative finite-difference step (times the scale above).
EPS_REL = 1e-7


def check_branch(branch: str) -> str:
    """Return ``branch`` or raise ValueError naming it."""
    if branch not in BRANCHES:
        raise ValueError(f"branch={branch!r} is not one of {BRANCHES}")
    return branch


def usable_stroke(params: PlantParams) -> tuple[float, float]:
    """Positions (x_lo, x_hi) [m] that have an operating point: the open interval inside
    :func:`pfpa_blocks.model.physics.reachable_stroke` (x_lo = 0 has no vent authority at
    p = p_atm; above x_hi the tank cannot hold the actuator)."""
    return physics.reachable_stroke(params)


def check_position(x: float, params: PlantParams) -> float:
    """Return ``x`` [m] as a float, or raise ValueError naming it if it is outside
    :func:`usable_stroke`."""
    x = float(x)
    lo, hi = usable_stroke(params)
    if not (math.isfinite(x) and lo < x < hi):
        raise ValueError(
            f"x={x!r} m ({x * 1e3:.4g} mm) is outside the usable stroke "
            f"({lo * 1e3:.4g}, {hi * 1e3:.4g}) mm: no rest operating point with the "
            f"chamber between p_atm and p_tank")
    return x


def open_loop(params: PlantParams | None = None) -> ct.InterconnectedSystem:
    """The package's valve and plant blocks wired together (no controller).

    Returns
    -------
    ct.InterconnectedSystem
        Inputs ``u`` [-] and ``f_load`` [N]; states ``plant_x`` [m], ``plant_v`` [m/s],
        ``plant_p`` [Pa]; outputs ``x``, ``v``, ``p``.
    """
    params = PlantParams() if params is None else params
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # plant output "a" is deliberately unused
        return ct.interconnect([blocks.valve(params), blocks.plant(params)],
                               inputs=list(INPUTS), outputs=list(OUTPUTS),
                               name="valve_plant", check_unused=False)


@dataclass(frozen=True)
class OperatingPointInfo:
    """A rest operating point of the valve + plant.

    Attributes
    ----------
    x : float
        Position [m].
    p_eq : float
        Equilibrium absolute pressure [Pa].
    states : ndarray
        ``(x, v, p)`` of the open loop.
    inputs : ndarray
        ``(u, f_load)``, both zero.
    residual : float
        Largest |state derivative| left, scaled by the state scales [1/s].
    """

    x: float
    p_eq: float
    states: np.ndarray = field(repr=False)
    inputs: np.ndarray = field(repr=False)
    residual: float = 0.0


def operating_point(x: float, params: PlantParams | None = None,
                    system: ct.InputOutputSystem | None = None) -> OperatingPointInfo:
    """Rest operating point at position x, found by ``ct.find_operating_point``.

    The position output is fixed to x, the velocity state to 0 and both inputs to 0;
    the free variables (the x state and the pressure) solve ``dv/dt = 0`` and
    ``y_x = x``. (``dx/dt = v = 0`` holds by construction and ``dp/dt = 0`` because the
    valve is closed and nothing moves.) The initial guess for the pressure is the
    middle of [p_atm, p_tank], not the answer.

    Parameters
    ----------
    x : float
        Position [m], inside :func:`usable_stroke`.
    params : PlantParams, optional
        Plant (default: the paper's).
    system : ct.InputOutputSystem, optional
        The open loop to use (default :func:`open_loop`).

    Raises
    ------
    ValueError
        If x is outside the usable stroke.
    RuntimeError
        If the root finder fails.
    """
    params = PlantParams() if params is None else params
    x = check_position(x, params)
    sys = open_loop(params) if system is None else system
    guess = [x, 0.0, 0.5 * (params.p_atm + params.p_tank)]
    op = ct.find_operating_point(sys, guess, [0.0, 0.0], [x, 0.0, 0.0],
                                 iu=[0, 1], ix=[1], iy=[0], idx=[1],
                                 return_result=True)
    states = np.asarray(op.states, dtype=float)
    rhs = np.asarray(sys._rhs(0.0, states, np.zeros(2)))
    residual = float(np.max(np.abs(rhs / np.asarray(STATE_SCALES))))
    if not op.result.success or residual > 1e-6 or abs(states[0] - x) > 1e-12:
        raise RuntimeError(f"find_operating_point failed at x={x!r} m: "
                           f"{op.result.message}; residual {residual:.3g}")
    return OperatingPointInfo(x=x, p_eq=float(states[2]), states=states,
                              inputs=np.zeros(2), residual=residual)


def _named_ss(A, B, C, D, name: str) -> ct.StateSpace:
    return ct.ss(A, B, C, D, states=list(STATES), inputs=list(INPUTS),
                 outputs=list(OUTPUTS), name=name)


def analytic_jacobian(x: float, params: PlantParams | None = None,
                      branch: str = "average") -> ct.StateSpace:
    """Linear model at the rest point x from the derivatives of the physics functions.

    With ``F = A_F (p - p_atm)``, ``dA_F/dx = -dA_F/dL`` and, at rest (v = 0, u = 0),

    ::

        A = [[0,                                      1,             0      ],
             [(-dA_F/dL (p - p_atm) - d(kx)/dx) / M,  -c / M,        A_F / M],
             [0,                                      -p A_F / V,    0      ]]
        B = [[0,                        0    ],
             [0,                        1 / M],
             [R T A_max Psi_branch / V, 0    ]]

    C = I (outputs x, v, p), D = 0. ``Psi_fill = Psi(P_tank, p)``, ``Psi_vent =
    Psi(p, P_atm)``, ``Psi_average`` their mean.

    Parameters
    ----------
    x : float
        Position [m].
    params : PlantParams, optional
        Plant (default: the paper's).
    branch : {"fill", "vent", "average"}
        Valve branch for the command column of B.

    Returns
    -------
    ct.StateSpace
        States ``plant_x, plant_v, plant_p``; inputs ``u, f_load``; outputs ``x, v, p``.
    """
    params = PlantParams() if params is None else params
    check_branch(branch)
    op = operating_point(x, params)
    x, p = op.x, op.p_eq
    M = params.mass
    area = float(physics.force_area(x, params))
    a21 = float(-physics.force_area_per_length(x, params) * (p - params.p_atm)
                - physics.spring_force_gradient(x, params)) / M
    a32 = float(-p * area / physics.volume(x, params))
    A = np.array([[0.0, 1.0, 0.0],
                  [a21, -params.damping / M, area / M],
                  [0.0, a32, 0.0]])
    psi = {"fill": float(physics.mass_flux(params.p_tank, p, params)),
           "vent": float(physics.mass_flux(p, params.p_atm, params))}
    psi["average"] = 0.5 * (psi["fill"] + psi["vent"])
    b3 = (params.gas_constant * params.temperature * params.valve_area_max * psi[branch]
          / float(physics.volume(x, params)))
    B = np.array([[0.0, 0.0], [0.0, 1.0 / M], [b3, 0.0]])
    return _named_ss(A, B, np.eye(3), np.zeros((3, 2)), f"analytic_{branch}")


def numeric_jacobian(x: float, params: PlantParams | None = None, branch: str = "average",
                     eps_rel: float = EPS_REL) -> ct.StateSpace:
    """Linear model at the rest point x by ``ct.linearize`` of the package's blocks.

    ``ct.linearize`` (python-control 0.10.2) takes forward differences with one absolute
    step ``eps`` for every state and input. Each column here comes from its own call
    with ``eps = eps_rel * scale`` (scales :data:`STATE_SCALES`, :data:`INPUT_SCALES`):
    1e-9 m, 1e-8 m/s, 1e-2 Pa, 1e-7 on u. The valve column uses ``+eps`` for the fill
    branch, ``-eps`` (a backward difference) for the vent branch, and the mean of the
    two for ``"average"``. Names are kept with ``copy_names=True``.

    Parameters
    ----------
    x : float
        Position [m].
    params : PlantParams, optional
        Plant (default: the paper's).
    branch : {"fill", "vent", "average"}
        Valve branch.
    eps_rel : float
        Relative step (> 0, default 1e-7).

    Returns
    -------
    ct.StateSpace
        Same signals as :func:`analytic_jacobian`.
    """
    params = PlantParams() if params is None else params
    check_branch(branch)
    if not (math.isfinite(eps_rel) and eps_rel > 0):
        raise ValueError(f"eps_rel={eps_rel!r} is outside the allowed range (0, inf)")
    sys = open_loop(params)
    op = operating_point(x, params, system=sys)
    cache = {}

    def lin(eps):
        if eps not in cache:
            cache[eps] = ct.linearize(sys, op.states, op.inputs, eps=eps, copy_names=True)
        return cache[eps]

    n, m = len(STATES), len(INPUTS)
    A, C = np.zeros((n, n)), np.zeros((n, n))
    B, D = np.zeros((n, m)), np.zeros((n, m))
    for i, scale in enumerate(STATE_SCALES):
        L = lin(eps_rel * scale)
        A[:, i], C[:, i] = L.A[:, i], L.C[:, i]
    valve_signs = {"fill": (1.0,), "vent": (-1.0,), "average": (1.0, -1.0)}[branch]
    for j, scale in enumerate(INPUT_SCALES):
        signs = valve_signs if INPUTS[j] == "u" else (1.0,)  # the load force is smooth
        cols = [lin(s * eps_rel * scale) for s in signs]
        B[:, j] = np.mean([L.B[:, j] for L in cols], axis=0)
        D[:, j] = np.mean([L.D[:, j] for L in cols], axis=0)
    ref = lin(eps_rel * STATE_SCALES[0])
    if tuple(ref.state_labels) != STATES or tuple(ref.input_labels) != INPUTS:
        raise RuntimeError(f"unexpected signal names from ct.linearize: states "
                           f"{ref.state_labels}, inputs {ref.input_labels}")
    return _named_ss(A, B, C, D, f"linearized_{branch}")


def default_linearize(x: float, params: PlantParams | None = None) -> ct.StateSpace:
    """``ct.linearize`` as a user would first call it (``eps = 1e-6`` on everything).

    Kept to document its pitfalls (see ``docs/linearization.md``): the valve column is
    the fill branch, and the pressure column is a difference of 1e-6 Pa on ~2e5 Pa.
    """
    params = PlantParams() if params is None else params
    sys = open_loop(params)
    op = operating_point(x, params, system=sys)
    return ct.linearize(sys, op.states, op.inputs, copy_names=True)


def linear_model(x: float, params: PlantParams | None = None, branch: str = "average",
                 method: str = "analytic") -> ct.StateSpace:
    """The linear valve + plant model at the rest point x.

    Parameters
    ----------
    x : float
        Position [m].
    params : PlantParams, optional
        Plant.
    branch : {"fill", "vent", "average"}
        Valve branch.
    method : {"analytic", "numeric"}
        :func:`analytic_jacobian` or :func:`numeric_jacobian`.
    """
    if method == "analytic":
        return analytic_jacobian(x, params, branch)
    if method == "numeric":
        return numeric_jacobian(x, params, branch)
    raise ValueError(f"method={method!r} is not one of ('analytic', 'numeric')")


def relative_error(A_test, A_ref) -> float:
    """Largest element-wise error of ``A_test`` against ``A_ref``, each element relative
    to its own magnitude where nonzero and to the largest |A_ref| of its row and
    column where the reference element is zero."""
    A_test, A_ref = np.atleast_2d(A_test), np.atleast_2d(A_ref)
    scale = np.maximum(np.abs(A_ref).max(axis=1, keepdims=True),
                       np.abs(A_ref).max(axis=0, keepdims=True))
    denom = np.where(A_ref != 0.0, np.abs(A_ref), np.maximum(scale, 1e-300))
    return float(np.max(np.abs(A_test - A_ref) / denom))


def siso(sys: ct.StateSpace, output: str = "x", input: str = "u") -> ct.StateSpace:
    """The single-input single-output channel ``input -> output`` of a linear model."""
    return sys[list(sys.output_labels).index(output), list(sys.input_labels).index(input)]


def velocity_gain(sys: ct.StateSpace, output: str = "x", input: str = "u") -> float:
    """Low-frequency gain of an integrating channel, ``lim_{s->0} s G(s)``.

    For ``u -> x`` it is the rest velocity per unit command [m/s]: the plant behaves
    as ``K_v / s`` well below its first lag.
    """
    g = ct.tf(siso(sys, output, input))
    num = np.asarray(g.num[0][0], dtype=float)[::-1]  # ascending powers of s
    den = np.asarray(g.den[0][0], dtype=float)[::-1]
    if abs(den[0]) > 1e-9 * np.abs(den).max() or len(den) < 2:
        raise ValueError(f"channel {input} -> {output} has no integrator (den(0)={den[0]!r})")
    return float(num[0] / den[1])


def closed_valve_stiffness(sys: ct.StateSpace) -> float:
    """Static stiffness [N/m] of the actuator with the valve closed: ``1 / (x/f_load)(0)``.

    The zero eigenvalue of A (conserved air mass) is not excited by a load force, so the
    load-to-position channel has a finite DC gain; it is evaluated as ``C (sI - A)^-1 B``
    at ``s = 1e-6 j |p1|`` (p1 the slowest nonzero pole) to step around the zero mode.
    The stiffness is the spring's gradient plus the trapped air spring plus the force
    area's shrinking with contraction.
    """
    eig = np.abs(np.linalg.eigvals(sys.A))
    s = 1e-6j * float(np.min(eig[eig > 1e-9 * eig.max()]))
    j_f, j_x = list(sys.input_labels).index("f_load"), list(sys.output_labels).index("x")
    resp = sys.C[j_x] @ np.linalg.solve(s * np.eye(sys.nstates) - sys.A, sys.B[:, j_f])
    return float(1.0 / resp.real)


def clean_poles(A) -> list:
    """Eigenvalues of A sorted by decreasing real part, with the numerically-zero one
    (|lambda| < 1e-9 max |lambda|, the conserved air mass) set to exactly 0."""
    eig = np.linalg.eigvals(np.asarray(A))
    tiny = np.abs(eig) < 1e-9 * np.abs(eig).max()
    eig = np.where(tiny, 0.0, eig)
    return sorted(eig.tolist(), key=lambda z: -z.real)


def stroke_analysis(positions_mm=STROKE_POSITIONS_MM, params: PlantParams | None = None,
                    branches=BRANCHES) -> list[dict]:
    """Poles, zeros and low-frequency behaviour of ``u -> x`` across the stroke.

    Returns
    -------
    list of dict
        One row per position and branch: ``x_mm``, ``p_eq_kpa`` (absolute),
        ``branch``, ``poles`` [rad/s] (complex; the conserved-mass pole exactly 0),
        ``zeros`` [rad/s], ``kv_mm_s`` (velocity per unit command, mm/s: ``u -> x`` is
        ``K_v / s`` at low frequency), ``closed_valve_stiffness`` [N/m] (the finite DC
        behaviour, load to position), and its parts: ``spring_gradient`` (d(kx)/dx),
        ``pneumatic_stiffness`` (the trapped air, ``-M a_vp a_pv`` of A) and
        ``area_stiffness`` (the force area shrinking with x), all [N/m].
    """
    params = PlantParams() if params is None else params
    rows = []
    for x_mm in positions_mm:
        x = float(x_mm) * 1e-3
        p = operating_point(x, params).p_eq
        for br in branches:
            sys = analytic_jacobian(x, params, br)
            g = siso(sys)
            spring = float(physics.spring_force_gradient(x, params))
            rows.append({
                "x_mm": float(x_mm), "p_eq_kpa": p / 1e3, "branch": br,
                "poles": clean_poles(sys.A),
                "zeros": sorted(np.atleast_1d(ct.zeros(g)).tolist(), key=lambda z: -z.real),
                "kv_mm_s": velocity_gain(sys) * 1e3,
                "closed_valve_stiffness": closed_valve_stiffness(sys),
                "spring_gradient": spring,
                "pneumatic_stiffness": float(-params.mass * sys.A[1, 2] * sys.A[2, 1]),
                "area_stiffness": float(-params.mass * sys.A[1, 0] - spring),
            })
    return rows


def bode_plot(path, positions_mm=STROKE_POSITIONS_MM, params: PlantParams | None = None,
              branch: str = "average", omega=None):
    """Bode plot of ``u -> x`` at each position, saved to ``path`` (PNG)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    omega = np.logspace(-1, 4.5, 400) if omega is None else omega
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for x_mm in positions_mm:
        g = siso(analytic_jacobian(x_mm * 1e-3, params, branch))
        resp = ct.frequency_response(g, omega)
        w = omega
        ax1.loglog(w, np.squeeze(resp.magnitude) * 1e3, label=f"x = {x_mm:g} mm")
        ax2.semilogx(w, np.degrees(np.unwrap(np.squeeze(resp.phase))))
    ax1.set_ylabel("|x/u| [mm per unit u]")
    ax1.set_title(f"valve command to position, {branch} branch, across the stroke")
    ax1.legend()
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [rad/s]")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def switched_model(x: float, params: PlantParams | None = None) -> ct.NonlinearIOSystem:
    """Piecewise-linear valve + plant at the rest point x: the linear model with the
    fill-branch B column for u >= 0 and the vent-branch column for u < 0.

    It keeps the one nonlinearity that no small-signal argument removes: the valve's
    flow is homogeneous of degree one in u with different slopes either side of zero, so
    the branch switch matters at *every* amplitude. Deviation variables: input ``u``
    [-], state ``dx, dv, dp`` (from the operating point), output ``x`` [m] (deviation).
    """
    params = PlantParams() if params is None else params
    fill, vent = analytic_jacobian(x, params, "fill"), analytic_jacobian(x, params, "vent")
    A, b_fill, b_vent = fill.A, fill.B[:, 0], vent.B[:, 0]

    def update(t, z, u, prm):
        return A @ z + (b_fill if u[0] >= 0.0 else b_vent) * u[0]

    return ct.nlsys(update, lambda t, z, u, prm: z[:1], inputs=["u"], outputs=["x"],
                    states=["dx", "dv", "dp"], name="switched_plant")
