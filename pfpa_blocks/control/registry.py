"""The controllers, by name: the one registry (layer ``control``).

Each :class:`ControllerSpec` declares everything the package needs to run a controller:

* ``chain``: the continuous-time blocks between the measurements and the valve command
  ``u`` (:func:`pfpa_blocks.closed_loop` wires them with the reference, valve and plant);
* ``sampled_chain``: the 1 kHz discrete chain (:mod:`pfpa_blocks.sim.sampled`, and the
  emulated rig);
* ``default_gains``: the gains used when none are given;
* ``firmware_id``: the controller's number in the firmware's SET_PARAMS
  (:data:`pfpa_blocks.rig.protocol.CONTROLLERS` reads it from here).

The chains and their signal names (``docs/architecture.md`` has the same table)::

    smc     smc (x v a p xd.. -> u_c, s) -> command_filter (u_c -> u, u_dot)
    pidsmc  smc (-> u_c, s) -> command_filter (u_c -> u_f, u_f_dot)
            -> pid_action (u_f, u_f_dot -> u)
    pid     pid (x, xd -> u_c) -> command_filter (u_c -> u, u_dot)

Without a command filter (``filter_params=None``) the SMC and PID laws output ``u``
directly; PIDSMC refuses (its integral and derivative act on the filtered command).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Callable

from ..model import blocks, valve
from . import controllers, estimators, pid
from ..model.params import FilterParams, PIDSMCGains, SMCGains

__all__ = ["ControllerSpec", "SampledChain", "CONTROLLERS", "SAMPLED_CONTROLLERS",
           "default_estimator",
           "OPEN_LOOP", "OPEN_LOOP_FIRMWARE_ID", "register_controller",
           "register_sampled_controller"]

#: The firmware's open-loop excitation mode (``Rig.run(controller="open", excitation=...)``).
#: Its valve command is a program of the tick index (:mod:`pfpa_blocks.sim.excitation`), not a
#: law of the measurements: it has no continuous chain, no discrete chain and no gains,
#: so it is not a :class:`ControllerSpec` in :data:`CONTROLLERS` (closed_loop, compare and
#: the sweeps iterate over the closed-loop controllers only). Its firmware id is declared
#: here beside theirs, and no controller may take it.
OPEN_LOOP = "open"
OPEN_LOOP_FIRMWARE_ID = 3


@dataclass(frozen=True)
class SampledChain:
    """A controller's discrete chain: law (step 4), filter (step 5), post gains (step 6)
    of ``docs/sampled-data.md``.

    Parameters
    ----------
    law : object
        ``law.step(state, k, meas, ref, Ts) -> (u_law, new_state, s)``; ``state`` is
        None at the first tick; return ``s = nan`` if the law has no sliding surface.
    filter : FilterParams or None
        Command filter, or None to feed the law's command straight to step 6/7.
    post : tuple (ki, kd) or None
        PIDSMC integral and derivative gains after the filter, or None.
    valve : tuple (deadband, width, tau) or None
        The valve in the law (``docs/smc-design.md``), applied after step 6 and before
        the saturation of step 7; None: off.
    """

    law: object
    filter: FilterParams | None
    post: tuple | None = None
    valve: tuple | None = None


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller.

    Attributes
    ----------
    name : str
        Key, e.g. ``"pidsmc"``.
    chain : callable
        ``chain(model, gains, filter_params)`` -> list of python-control systems whose
        inputs are among the measurements and reference signals and whose last output is
        the valve command ``u``. ``filter_params`` may be None (no command filter).
    default_gains : callable
        ``default_gains(model)`` -> the gains used when none are given.
    sampled_chain : callable or None
        ``sampled_chain(model, gains, filter_params)`` -> :class:`SampledChain`; None if
        the controller has no discrete form.
    firmware_id : int or None
        Its number in the firmware (SET_PARAMS field ``controller``); None if the
        firmware does not run it.
    description : str
        One line for tables and help text.
    default_estimator : str or None
        The estimator (a name in :data:`pfpa_blocks.control.estimators.ESTIMATORS`) the
        realistic setting and ``estimator="default"`` use for this controller, chosen by
        the law score of ``docs/estimation.md`` ("The estimate as the law sees it"); None:
        :data:`pfpa_blocks.control.estimators.DEFAULT_ESTIMATOR`.
    """

    name: str
    chain: Callable
    default_gains: Callable
    sampled_chain: Callable | None = None
    firmware_id: int | None = None
    description: str = ""
    default_estimator: str | None = None


CONTROLLERS: dict[str, ControllerSpec] = {}


def register_controller(name: str, chain: Callable, default_gains: Callable,
                        description: str = "", sampled_chain: Callable | None = None,
                        firmware_id: int | None = None,
                        default_estimator: str | None = None) -> ControllerSpec:
    """Register a controller so :func:`~pfpa_blocks.closed_loop`, ``pfpa compare`` and
    (with ``sampled_chain``) :mod:`pfpa_blocks.sim.sampled` know it.

    Parameters are the fields of :class:`ControllerSpec`. Registering a name again
    replaces its entry. Returns the new entry.
    """
    if firmware_id is not None:
        taken = {s.firmware_id: s.name for s in CONTROLLERS.values() if s.name != name}
        taken[OPEN_LOOP_FIRMWARE_ID] = OPEN_LOOP
        if firmware_id in taken:
            raise ValueError(f"firmware_id={firmware_id!r} is already used by "
                             f"{taken[firmware_id]!r}; used ids: {sorted(taken)}")
    if default_estimator is not None:
        estimators.make_estimator(default_estimator)  # ValueError naming an unknown one
    spec = ControllerSpec(name, chain, default_gains, sampled_chain, firmware_id, description,
                          default_estimator)
    CONTROLLERS[name] = spec
    return spec


def register_sampled_controller(name: str, builder: Callable) -> ControllerSpec:
    """Give the registered controller ``name`` its discrete chain
    ``builder(model, gains, filter_params) -> SampledChain``."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller={name!r} is not registered; register it with "
                         f"register_controller first; registered: {sorted(CONTROLLERS)}")
    old = CONTROLLERS[name]
    return register_controller(old.name, old.chain, old.default_gains, old.description,
                               builder, old.firmware_id, old.default_estimator)


def default_estimator(name: str) -> str:
    """The estimator name the controller ``name`` runs by default (its registry entry's
    ``default_estimator``, else :data:`pfpa_blocks.control.estimators.DEFAULT_ESTIMATOR`,
    also for a name that is not registered)."""
    spec = CONTROLLERS.get(name)
    if spec is None or spec.default_estimator is None:
        return estimators.DEFAULT_ESTIMATOR
    return spec.default_estimator


class _SampledChains(Mapping):
    """Read-only view ``name -> sampled_chain`` of the controllers that have one."""

    def __getitem__(self, name):
        spec = CONTROLLERS[name]
        if spec.sampled_chain is None:
            raise KeyError(name)
        return spec.sampled_chain

    def __iter__(self):
        return (name for name, spec in CONTROLLERS.items() if spec.sampled_chain is not None)

    def __len__(self):
        return sum(1 for _ in self)


#: The discrete chains of the registered controllers, by name (a view of
#: :data:`CONTROLLERS`, not a second registry).
SAMPLED_CONTROLLERS: Mapping = _SampledChains()


def _filtered(law, filter_params, name="command_filter", output="u"):
    """The law block followed by the command filter (``u_c -> output``), or the law
    alone with its output named ``output`` when there is no filter."""
    if filter_params is None:
        return [law(output)]
    return [law("u_c"), blocks.command_filter(filter_params, input="u_c", output=output,
                                              name=name)]


def _require_filter(name, filter_params):
    if filter_params is None:
        raise ValueError(f"filter_params=None is not allowed for {name!r}: its integral and "
                         "derivative act on the filtered command (Eq 30); give a FilterParams")


def _valve_out(gains):
    """The name of the chain's last output: ``u``, or ``u_w`` (the opening the law wants)
    when the valve in the law (``docs/smc-design.md``) follows it."""
    return "u" if gains.valve_options() is None else "u_w"


def _with_valve(chain, gains):
    """The chain with the valve in the law appended (``u_w -> u``) when ``gains`` turn it
    on."""
    opts = gains.valve_options()
    if opts is None:
        return chain
    return [*chain, valve.compensation_block(*opts, input="u_w", output="u")]


def _smc_chain(model, gains, filter_params):
    out = _valve_out(gains)
    return _with_valve(_filtered(lambda o: controllers.smc(model, gains, output=o),
                                 filter_params, output=out), gains)


def _pidsmc_chain(model, gains, filter_params):
    _require_filter("pidsmc", filter_params)
    return _with_valve([controllers.smc(model, gains, output="u_c"),
                        blocks.command_filter(filter_params, input="u_c", output="u_f"),
                        controllers.pid_action(gains, input="u_f", output=_valve_out(gains))],
                       gains)


def _pid_chain(model, gains, filter_params):
    return _filtered(lambda out: pid.pid(gains, output=out), filter_params)


def _smc_sampled(model, gains, filter_params):
    return SampledChain(controllers.SMCLaw(model, gains), filter_params, None,
                        gains.valve_options())


def _pidsmc_sampled(model, gains, filter_params):
    _require_filter("pidsmc", filter_params)
    return SampledChain(controllers.SMCLaw(model, gains), filter_params, (gains.ki, gains.kd),
                        gains.valve_options())


def _pid_sampled(model, gains, filter_params):
    return SampledChain(pid.SampledPIDLaw(gains), filter_params, None)


# default_estimator: each controller's by the law score's rule (docs/estimation.md, "The
# estimate as the law sees it"; benchmarks/data/law_scores.md), never by tracking error
register_controller("smc", _smc_chain, lambda model: SMCGains(),
                    "sliding mode control (Eq 29, corrected), Table 3 gains",
                    sampled_chain=_smc_sampled, firmware_id=0, default_estimator="model")
register_controller("pidsmc", _pidsmc_chain, lambda model: PIDSMCGains(),
                    "SMC + integral/derivative after the 20 Hz filter (Eq 30), Table 4 gains",
                    sampled_chain=_pidsmc_sampled, firmware_id=1, default_estimator="kalman")
register_controller("pid", _pid_chain, pid.default_gains,
                    "classical PID, loop-shaped at mid-stroke (5 Hz, 60 deg), "
                    "clamping anti-windup, 20 Hz command filter",
                    sampled_chain=_pid_sampled, firmware_id=2, default_estimator="model")
