"""State estimation for the 1 kHz controller: x_meas, p_meas (and the previous command)
in, x_hat, v_hat, a_hat out (layer ``control``).

Every estimator is a frozen dataclass with the same two faces:

* ``step(memory, x_k, p_k, u_prev, gains, Ts) -> (memory, x_hat, v_hat, a_hat)``, the
  cheap per-tick function :func:`pfpa_blocks.sim.sampled.controller_step` calls, with
  ``gains(Ts)`` the constants it needs (computed once);
* :func:`estimator_system`: the same ``step`` as a python-control discrete-time system
  (``dt = Ts``) with named signals -- inputs ``x_meas``, ``p_meas`` (and ``u_prev`` for
  the model-aided one), outputs ``x_hat``, ``v_hat``, ``a_hat`` -- for frequency
  responses, noise gains and interconnection. Linear estimators give a ``ct.ss`` whose
  matrices are read off ``step`` itself (it is linear), so the two cannot disagree.

The registry :data:`ESTIMATORS` names them:

``"differences"``  :class:`Estimator` -- the firmware's cascaded
                   filtered backward differences (100 / 50 Hz), the sampled-data contract.
``"tracking"``     :class:`TrackingEstimator` -- alpha-beta-gamma
                   tracker with its poles placed at one bandwidth.
``"kalman"``       :class:`KalmanEstimator` -- steady-state Kalman filter on a
                   jerk-driven triple integrator, gains from ``ct.dlqe``.
``"model"``        :class:`ModelAidedEstimator` -- the same filter structure, predicting
                   the acceleration with the controller's model ``x''' = f + g A_v``
                   (:func:`pfpa_blocks.control.controllers.smc_terms`) and the command applied in
                   the previous tick.

Design choices (process noise, the default and the rule that chose it) are in
``docs/estimation.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import control as ct
import numpy as np

from ..model import physics, sensors
from ..model.params import PlantParams, check_range
from . import controllers


#: The control period the estimators are designed for by default [s].
TS_DEFAULT = 1e-3

#: Standard deviation of the white jerk [m/s^3] the Kalman filters are designed for
#: (docs/estimation.md, "Process noise"): 1 % of the smallest full-valve jerk
#: ``g A_max`` over the paper's trajectories (1.31e4 m/s^3, venting at 4.4 mm), i.e. the
#: jerk of a valve command change of 0.01 per tick; the trajectories themselves need at
#: most ``A w^3`` = 2.05 m/s^3 (1 Hz).
JERK_STD = 130.0


def _default_position_noise_std() -> float:
    """Position noise [m] of the realistic sensors (:mod:`pfpa_blocks.model.sensors` defaults)."""
    return math.sqrt(sensors.position_noise_variance(sensors.Potentiometer(), sensors.ADC(),
                                                     sensors.NOISE_VOLTS_DEFAULT))


def _noise_std_or_default(x_noise_std) -> float:
    return _default_position_noise_std() if x_noise_std is None else float(x_noise_std)


@dataclass(frozen=True)
class Estimator:
    """Velocity and acceleration by cascaded filtered backward differences
    (``docs/sampled-data.md`` step 2): ``alpha = 1 - exp(-2 pi f_c Ts)``.

    Parameters
    ----------
    f_v : float
        Cut-off of the velocity low-pass [Hz] (default 100), in (0, 1/(2 Ts)).
    f_a : float
        Cut-off of the acceleration low-pass [Hz] (default 50), in (0, 1/(2 Ts)).
    """

    f_v: float = 100.0
    f_a: float = 50.0

    def __post_init__(self):
        check_range("f_v", self.f_v, 0.0, None)
        check_range("f_a", self.f_a, 0.0, None)

    def alphas(self, Ts: float):
        """Smoothing factors (alpha_v, alpha_a) at sampling period Ts [s]."""
        nyq = 0.5 / Ts
        check_range("f_v", self.f_v, 0.0, nyq)
        check_range("f_a", self.f_a, 0.0, nyq)
        return (1.0 - math.exp(-2.0 * math.pi * self.f_v * Ts),
                1.0 - math.exp(-2.0 * math.pi * self.f_a * Ts))

    def gains(self, Ts: float):
        """Per-tick constants for :meth:`step` (here the smoothing factors)."""
        return self.alphas(Ts)

    def step(self, memory, x_k, p_k, u_prev, gains, Ts):
        """One tick (the estimator interface of :mod:`pfpa_blocks.control.estimators`).

        Parameters
        ----------
        memory : tuple
            ``(x_{k-1}, v_{k-1}, a_{k-1})``: the previous *measured* position [m] and
            the previous estimates [m/s, m/s^2].
        x_k, p_k : float
            Measured position [m] and pressure [Pa] (the pressure is not used).
        u_prev : float
            Command applied in the previous tick [-] (not used).
        gains : tuple
            :meth:`gains` at ``Ts``.
        Ts : float
            Control period [s].

        Returns
        -------
        memory, x_hat, v_hat, a_hat
            The new memory and the estimates; ``x_hat`` is the measured ``x_k``.
        """
        v_k, a_k = estimator_step(x_k, memory[0], memory[1], memory[2], gains[0], gains[1],
                                  Ts)
        return (x_k, v_k, a_k), x_k, v_k, a_k


@dataclass(frozen=True)
class TrackingEstimator:
    """The default estimator (``"tracking"``; the firmware runs it: SET_PARAMS ``estimator`` 1):
    a steady-state alpha-beta-gamma tracker on a constant-acceleration model,

        predict  x- = x + Ts v + Ts^2 a / 2,  v- = v + Ts a,  a- = a
        correct  r = x_k - x-;  (x, v, a) = (x-, v-, a-) + (k1, k2, k3) r

    with the gains placing the three poles of the estimation error at
    ``exp(-2 pi bandwidth Ts)`` (Ackermann). One tuning knob, ~12 multiplications per tick.

    Parameters
    ----------
    bandwidth_hz : float
        Pole location of the error dynamics [Hz], in (0, 1/(2 Ts)) (default 20).
    """

    bandwidth_hz: float = 20.0

    def __post_init__(self):
        check_range("bandwidth_hz", self.bandwidth_hz, 0.0, None)

    def gains(self, Ts: float):
        """(k1, k2, k3) for sampling period Ts."""
        check_range("bandwidth_hz", self.bandwidth_hz, 0.0, 0.5 / Ts)
        A = kinematic_matrix(Ts)
        Cp = np.array([[1.0, 0.0, 0.0]]) @ A          # the error is corrected after predicting
        pole = math.exp(-2.0 * math.pi * self.bandwidth_hz * Ts)
        obs = np.vstack([Cp, Cp @ A, Cp @ A @ A])
        phi = np.linalg.matrix_power(A - pole * np.eye(3), 3)
        K = phi @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))
        # filter form: e_k = (I - K C) A e_{k-1} = (A - K C A) e_{k-1}: Ackermann on (A, CA)
        return tuple(float(k) for k in K)

    def step(self, memory, x_k, p_k, u_prev, gains, Ts):
        """One tick, as :meth:`Estimator.step`; the memory is the estimate
        ``(x_hat, v_hat, a_hat)`` of the previous tick."""
        est = tracker_step(memory, x_k, gains, Ts)
        return (est,) + est


def kinematic_matrix(Ts: float) -> np.ndarray:
    """One tick of the constant-acceleration model, state ``(x, v, a)``:
    ``[[1, Ts, Ts^2/2], [0, 1, Ts], [0, 0, 1]]``."""
    return np.array([[1.0, Ts, 0.5 * Ts * Ts], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])


def tracker_step(memory, x_k, gains, Ts, a_predicted=None):
    """Predict with :func:`kinematic_matrix`, correct with the position residual. Pure.

    ``x- = x + Ts v + Ts^2 a / 2``, ``v- = v + Ts a``, ``a- = a`` (or ``a_predicted``
    when a model predicts the acceleration), ``r = x_k - x-``,
    ``(x, v, a) = (x-, v-, a-) + (k1, k2, k3) r``. Returns the new ``(x, v, a)``.
    """
    x, v, a = memory
    xp = x + Ts * v + 0.5 * Ts * Ts * a
    vp = v + Ts * a
    ap = a if a_predicted is None else a_predicted
    r = x_k - xp
    return xp + gains[0] * r, vp + gains[1] * r, ap + gains[2] * r


def estimator_step(x_k, x_prev, v_prev, a_prev, alpha_v, alpha_a, Ts):
    """One tick of the estimator; returns (v_k, a_k). Pure; vectorised.

    ``v_raw = (x_k - x_{k-1})/Ts; v_k = v_{k-1} + alpha_v (v_raw - v_{k-1})``,
    ``a_raw = (v_k - v_{k-1})/Ts; a_k = a_{k-1} + alpha_a (a_raw - a_{k-1})``.
    """
    v_raw = (x_k - x_prev) / Ts
    v_k = v_prev + alpha_v * (v_raw - v_prev)
    a_raw = (v_k - v_prev) / Ts
    a_k = a_prev + alpha_a * (a_raw - a_prev)
    return v_k, a_k




class KalmanDesign(NamedTuple):
    """A steady-state Kalman design ``x_{k+1} = A x_k + G w_k``, ``y_k = C x_k + n_k``.

    ``L`` is ``ct.dlqe``'s predictor gain, ``P`` the prior covariance, ``M = P C^T (C P
    C^T + R)^-1`` the filter gain the tick uses (``x_k|k = x_k|k-1 + M r_k``), ``poles``
    the eigenvalues of ``(I - M C) A`` (the estimation error's dynamics)."""

    A: np.ndarray
    G: np.ndarray
    C: np.ndarray
    Q: float
    R: float
    L: np.ndarray
    P: np.ndarray
    M: np.ndarray
    poles: np.ndarray


def kalman_design(A, G, jerk_std: float, x_noise_std: float) -> KalmanDesign:
    """Steady-state gains for white jerk of std ``jerk_std`` [m/s^3] entering through G
    and white position noise of std ``x_noise_std`` [m] (``ct.dlqe``)."""
    C = np.array([[1.0, 0.0, 0.0]])
    Q, R = jerk_std ** 2, x_noise_std ** 2
    L, P, _ = ct.dlqe(A, G, C, Q, R)
    M = P @ C.T / ((C @ P @ C.T).item() + R)
    poles = np.linalg.eigvals((np.eye(3) - M @ C) @ A)
    return KalmanDesign(A, G, C, Q, R, np.asarray(L), P, M, poles)


def _check_noise(name: str, value):
    if value is not None:
        check_range(name, float(value), 0.0, None)


@dataclass(frozen=True)
class KalmanEstimator:
    """Steady-state Kalman filter on the triple integrator ``x''' = w``, ``w`` white jerk
    held over each tick (``G = [Ts^3/6, Ts^2/2, Ts]``), position measured with white noise.

    Per tick it is the tracker of :func:`tracker_step` with the
    filter gains ``M`` of :func:`kalman_design`.

    Parameters
    ----------
    jerk_std : float
        Process noise, std of the jerk [m/s^3] (default :data:`JERK_STD`), > 0.
    x_noise_std : float or None
        Measurement noise, std of the measured position [m], > 0; None (default): from
        the realistic sensors, ``sqrt(LSB^2/12 + (noise volts in metres)^2)``
        (:meth:`pfpa_blocks.control.sensing.SensorSuite.position_noise_variance`).
    """

    jerk_std: float = JERK_STD
    x_noise_std: float | None = None

    def __post_init__(self):
        _check_noise("jerk_std", self.jerk_std)
        _check_noise("x_noise_std", self.x_noise_std)

    def noise_std(self) -> float:
        """The measurement noise std the design uses [m]."""
        return _noise_std_or_default(self.x_noise_std)

    def design(self, Ts: float = TS_DEFAULT) -> KalmanDesign:
        """The Kalman design at sampling period Ts [s]."""
        G = np.array([[Ts ** 3 / 6.0], [Ts * Ts / 2.0], [Ts]])
        return kalman_design(kinematic_matrix(Ts), G, self.jerk_std, self.noise_std())

    def gains(self, Ts: float):
        """Filter gains (m1, m2, m3) for :meth:`step`."""
        return tuple(float(m) for m in self.design(Ts).M[:, 0])

    def step(self, memory, x_k, p_k, u_prev, gains, Ts):
        """One tick, as :meth:`Estimator.step`; the memory is the
        estimate ``(x_hat, v_hat, a_hat)`` of the previous tick."""
        est = tracker_step(memory, x_k, gains, Ts)
        return (est,) + est


@dataclass(frozen=True)
class ModelAidedEstimator:
    """Kalman filter whose acceleration prediction is the controller's model.

    The model ``x''' = f + g A_v`` (:func:`pfpa_blocks.control.controllers.smc_terms`, the
    terms the SMC law evaluates every tick) is linear in ``a`` through the damping,
    ``f = f_0 - beta a`` with ``beta = c / M`` (8800 1/s: far faster than the tick, so a
    one-tick Euler step of it would be unstable). Over one tick with the previous
    command held, ``a`` therefore follows its exact zero-order-hold solution

        a- = phi a + (1 - phi) / beta (f_0 + g A_v(u_{k-1})),   phi = exp(-beta Ts),

    with ``f_0``, ``g`` from the previous estimate and the measured pressure, ``g`` on the
    fill branch for ``A_v >= 0``, else the vent branch. ``x-``, ``v-`` follow the
    kinematics and the position residual corrects all three with the gains of
    :func:`kalman_design` for this model (``A = [[1, Ts, Ts^2/2], [0, 1, Ts], [0, 0,
    phi]]``, jerk entering ``a`` through ``(1 - phi) / beta``).

    Parameters
    ----------
    jerk_std : float
        Std of the model's jerk error [m/s^3] (default :data:`JERK_STD`, as the Kalman
        filter's, so that the two differ only by the model), > 0.
    x_noise_std : float or None
        As :class:`KalmanEstimator`.
    model : PlantParams or None
        The plant model; None: the controller's own (``sampled_controller`` binds it;
        on its own the paper's).
    """

    jerk_std: float = JERK_STD
    x_noise_std: float | None = None
    model: PlantParams | None = None

    def __post_init__(self):
        _check_noise("jerk_std", self.jerk_std)
        _check_noise("x_noise_std", self.x_noise_std)

    def noise_std(self) -> float:
        """The measurement noise std the design uses [m]."""
        return _noise_std_or_default(self.x_noise_std)

    def plant_model(self) -> PlantParams:
        return PlantParams() if self.model is None else self.model

    def design(self, Ts: float = TS_DEFAULT) -> KalmanDesign:
        """The Kalman design of the model's linear part at sampling period Ts [s]."""
        beta = self.plant_model().damping / self.plant_model().mass
        phi = math.exp(-beta * Ts)
        A = kinematic_matrix(Ts)
        A[2, 2] = phi
        G = np.array([[Ts ** 3 / 6.0], [Ts * Ts / 2.0], [(1.0 - phi) / beta]])
        return kalman_design(A, G, self.jerk_std, self.noise_std())

    def gains(self, Ts: float):
        """``(m1, m2, m3, phi, (1 - phi)/beta)`` for :meth:`step`."""
        d = self.design(Ts)
        return tuple(float(m) for m in d.M[:, 0]) + (float(d.A[2, 2]), float(d.G[2, 0]))

    def step(self, memory, x_k, p_k, u_prev, gains, Ts):
        """One tick, as :meth:`Estimator.step`; the memory is the
        estimate ``(x_hat, v_hat, a_hat)`` of the previous tick."""
        est = model_aided_step(memory, float(x_k), float(p_k), float(u_prev), gains, Ts,
                               self.plant_model())
        est = tuple(float(q) for q in est)
        return (est,) + est


def model_aided_step(memory, x_k, p_k, u_prev, gains, Ts, model):
    """One tick of :class:`ModelAidedEstimator` on numbers (the compiled kernel calls it
    too). Pure.

    ``memory`` is the previous estimate ``(x, v, a)``, ``p_k`` the measured pressure
    [Pa], ``u_prev`` the command applied in the previous tick [-], ``gains``
    ``(m1, m2, m3, phi, (1 - phi)/beta)``, ``model`` the plant model. Returns the new
    ``(x, v, a)``.
    """
    x, v, a = memory
    f0, g_fill, g_vent = controllers.smc_terms(x, v, 0.0, p_k, model)
    area = physics.valve_aperture(u_prev, model)
    g = g_fill if area >= 0.0 else g_vent
    a_pred = gains[3] * a + gains[4] * (f0 + g * area)
    return tracker_step(memory, x_k, gains, Ts, a_pred)


@dataclass(frozen=True)
class GivenGainsTracker:
    """The predict-correct step of :func:`tracker_step` with its
    filter gains given rather than designed: what the firmware runs for ``"tracking"`` and
    ``"kalman"``, with the gains a SET_PARAMS carries (the emulated rig uses it). Not a
    design of its own, so not in :data:`ESTIMATORS`.

    Parameters
    ----------
    k1, k2, k3 : float
        Position [-], velocity [1/s] and acceleration [1/s^2] gains on the residual.
    """

    k1: float
    k2: float
    k3: float

    def gains(self, Ts: float):
        """(k1, k2, k3), whatever Ts."""
        return (float(self.k1), float(self.k2), float(self.k3))

    step = TrackingEstimator.step


#: The estimators by name: name -> class (its defaults are the named estimator).
ESTIMATORS: dict[str, type] = {}


def register_estimator(name: str, cls: type) -> None:
    """Register an estimator class (``gains(Ts)`` and ``step`` as above) under a name."""
    ESTIMATORS[name] = cls


register_estimator("differences", Estimator)
register_estimator("tracking", TrackingEstimator)
register_estimator("kalman", KalmanEstimator)
register_estimator("model", ModelAidedEstimator)


def estimator_name(est) -> str:
    """The registry name of an estimator instance (ValueError if its class is not
    registered)."""
    for name, cls in ESTIMATORS.items():
        if type(est) is cls:
            return name
    raise ValueError(f"estimator={est!r} is not an instance of a registered estimator; "
                     f"allowed: {sorted(ESTIMATORS)}")


#: The estimator of the ``"realistic"`` setting and of ``pfpa compare --realistic``,
#: chosen by the rule of docs/estimation.md from the estimation scores; declared here
#: once (:class:`pfpa_blocks.control.sensing.SensorSuite` takes it as its default).
DEFAULT_ESTIMATOR = "tracking"

#: The estimator the firmware runs by default (SET_PARAMS ``estimator``; so the emulated
#: rig, FIL and the contract's default, :func:`pfpa_blocks.sim.sampled.sampled_controller`):
#: the default above, which the firmware runs in fixed point (docs/firmware.md).
FIRMWARE_ESTIMATOR = DEFAULT_ESTIMATOR


def make_estimator(name: str, **params):
    """The estimator registered as ``name`` ("default": :data:`DEFAULT_ESTIMATOR`), with
    its dataclass fields overridden by ``params``."""
    key = DEFAULT_ESTIMATOR if name == "default" else name
    if key not in ESTIMATORS:
        raise ValueError(f"estimator={name!r} is not registered; allowed: "
                         f"{sorted(ESTIMATORS)} or 'default'")
    return ESTIMATORS[key](**params)


def resolve_estimator(estimator, model: PlantParams | None = None,
                      default: str = DEFAULT_ESTIMATOR):
    """The estimator an ``estimator`` argument means, bound to ``model``.

    The one place that reads the estimator arguments' vocabulary: an estimator object
    (itself: one of :data:`ESTIMATORS` or a user's with the same ``gains``/``step``
    interface), a registered name, ``"default"`` (the estimator registered as
    ``default``) or ``None`` (no estimator: the exact velocity and acceleration, the
    ``"sampled"`` setting). A model-aided estimator without a model gets ``model``.
    An unknown name is a ValueError naming it.
    """
    if estimator is None:
        return None
    if isinstance(estimator, str):
        estimator = make_estimator(default if estimator == "default" else estimator)
    return bind_model(estimator, model) if model is not None else estimator


def bind_model(est, model: PlantParams):
    """The estimator with ``model`` filled in where it uses the plant model and has none."""
    if hasattr(est, "model") and est.model is None:
        return replace(est, model=model)
    return est


def uses_command(est) -> bool:
    """Whether the estimator reads the pressure and the previous command (model-aided)."""
    return hasattr(est, "model")


ESTIMATOR_STATES = ["x_mem", "v_mem", "a_mem"]
ESTIMATOR_OUTPUTS = ["x_hat", "v_hat", "a_hat"]


def estimator_system(est, Ts: float = TS_DEFAULT, name: str = "estimator"):
    """The estimator as a python-control discrete-time system (``dt = Ts``).

    Parameters
    ----------
    est : object
        An estimator instance (see :data:`ESTIMATORS`) or a registered name.
    Ts : float
        Sampling period [s], in (0, 0.1].
    name : str
        System name.

    Returns
    -------
    ct.StateSpace or ct.NonlinearIOSystem
        State: the estimator's memory (``x_mem, v_mem, a_mem``); inputs ``x_meas`` [m],
        ``p_meas`` [Pa] (and ``u_prev`` [-] for the model-aided estimator); outputs
        ``x_hat`` [m], ``v_hat`` [m/s], ``a_hat`` [m/s^2]. Linear estimators are a
        ``ct.ss`` (matrices read off ``step`` by superposition, exact for a linear step);
        the model-aided one is a ``ct.nlsys`` calling ``step``.
    """
    check_range("Ts", Ts, 0.0, 0.1, high_open=False)
    if isinstance(est, str):
        est = make_estimator(est)
    gains = est.gains(Ts)
    if uses_command(est):
        est = bind_model(est, est.plant_model())

        def update(t, z, u, prm):
            return np.array(est.step(tuple(z), u[0], u[1], u[2], gains, Ts)[0])

        def output(t, z, u, prm):
            return np.array(est.step(tuple(z), u[0], u[1], u[2], gains, Ts)[1:])

        return ct.nlsys(update, output, dt=Ts, name=name, states=ESTIMATOR_STATES,
                        inputs=["x_meas", "p_meas", "u_prev"], outputs=ESTIMATOR_OUTPUTS)

    def run(z, x, p):
        out = est.step(tuple(z), x, p, 0.0, gains, Ts)
        return np.array(out[0]), np.array(out[1:])

    n, m = 3, 2
    A, C = np.zeros((n, n)), np.zeros((n, n))
    B, D = np.zeros((n, m)), np.zeros((n, m))
    for i in range(n):
        A[:, i], C[:, i] = run(np.eye(n)[i], 0.0, 0.0)
    for j in range(m):
        B[:, j], D[:, j] = run(np.zeros(n), *np.eye(m)[j])
    return ct.ss(A, B, C, D, dt=Ts, name=name, states=ESTIMATOR_STATES,
                 inputs=["x_meas", "p_meas"], outputs=ESTIMATOR_OUTPUTS)


def rest_estimates(est, Ts: float = TS_DEFAULT, x_noise_std: float | None = None,
                   n: int = 20000, seed: int = 0, x0: float = 12.7e-3,
                   model: PlantParams | None = None):
    """``(x_hat, v_hat, a_hat, p0)``: the estimates [m, m/s, m/s^2] of ``n`` ticks when the
    measured position is a constant ``x0`` [m] plus white noise of std ``x_noise_std`` [m]
    (default: the realistic sensors'), the pressure at its equilibrium ``p0`` [Pa] in
    ``model`` (default the paper's, also the model-aided estimator's if it has none) and
    no command (an array of shape (n, 3), and ``p0``)."""
    est = make_estimator(est) if isinstance(est, str) else est
    model = PlantParams() if model is None else model
    est = bind_model(est, model)
    sigma = _noise_std_or_default(x_noise_std)
    _check_noise("x_noise_std", sigma)
    gains = est.gains(Ts)
    rng = np.random.default_rng(seed)
    p0 = float(physics.equilibrium_pressure(x0, model))
    mem = (x0, 0.0, 0.0)
    out = np.empty((n, 3))
    for k, w in enumerate(rng.standard_normal(n)):
        mem, x, v, a = est.step(mem, x0 + sigma * w, p0, 0.0, gains, Ts)
        out[k] = x, v, a
    return out, p0


def error_bandwidth(est, Ts: float = TS_DEFAULT) -> float:
    """The estimator's bandwidth [rad/s]: ``-ln|z| / Ts`` for its slowest error pole
    ``z`` (poles at 0, dead-beat, are left out): the error dynamics ``(I - M C) A`` of a
    Kalman design, else the state matrix of :func:`estimator_system` (for a linear
    estimator the error dynamics)."""
    est = make_estimator(est) if isinstance(est, str) else est
    if hasattr(est, "design"):
        poles = np.asarray(est.design(Ts).poles)
    else:
        poles = np.linalg.eigvals(np.asarray(estimator_system(est, Ts).A))
    mags = np.abs(poles)
    mags = mags[mags > 1e-12]
    return float(-math.log(float(np.max(mags))) / Ts)


def noise_gain(est, Ts: float = TS_DEFAULT, x_noise_std: float | None = None,
               n: int = 20000, seed: int = 0, x0: float = 12.7e-3):
    """Std of (v_hat, a_hat) [m/s, m/s^2] when the measured position is a constant
    ``x0`` [m] plus white noise of std ``x_noise_std`` [m] (default: the realistic
    sensors'), pressure at its equilibrium and no command: the noise the estimator passes
    to the law at rest. Run through ``step`` for ``n`` ticks (the first 10 % dropped)."""
    out, _ = rest_estimates(est, Ts, x_noise_std, n, seed, x0)
    tail = out[n // 10:]
    return float(np.std(tail[:, 1])), float(np.std(tail[:, 2]))


def estimation_errors(result, t_start: float = 2.0) -> dict:
    """RMS and max of ``v_hat - v`` [m/s] and ``a_hat - a`` [m/s^2] over ``t >= t_start``
    of a :func:`pfpa_blocks.sim.sampled.simulate_sampled` result: the estimates the law used
    at each tick against the plant's true states at that tick.

    Returns a dict with ``v_rms_err``, ``v_max_err``, ``a_rms_err``, ``a_max_err``.
    """
    t = np.asarray(result.time)
    keep = t >= t_start
    if not np.any(keep):
        raise ValueError(f"t_start={t_start!r} s is outside the allowed range "
                         f"[0, {t[-1]:g}] s of the result")
    out = {}
    for q in ("v", "a"):
        err = (np.asarray(result[f"{q}_est"]) - np.asarray(result[q]))[keep]
        out[f"{q}_rms_err"] = float(np.sqrt(np.mean(err * err)))
        out[f"{q}_max_err"] = float(np.max(np.abs(err)))
    return out
