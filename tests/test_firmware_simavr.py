"""The real firmware ELF in simavr (firmware/sim/pfpa_sim.c): timing, telemetry, safety.

``make -C firmware check`` builds the ELF with avr-gcc against Debian's Arduino core, builds
the harness against libsimavr, runs it (16 MHz ATmega2560, a PFPA plant model on the ADC
inputs, the valve read from OCR4A, the host side of the protocol on UART0) and writes
``firmware/build/report.json``. Each check in the report is asserted here on its own, so
a failure names the behaviour; several numbers are also re-checked from the raw report.
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from conftest import require_tools
from pfpa_blocks.control.estimators import FIRMWARE_ESTIMATOR
from pfpa_blocks.rig import protocol as P

ROOT = Path(__file__).resolve().parents[1]
FW = ROOT / "firmware"
REPORT = FW / "build" / "report.json"
BUDGET = 16000          # cycles per 1 ms tick at 16 MHz


def _make_report(target: str, path: Path) -> dict:
    """Run ``make -C firmware <target>`` (the harness) and read the report it writes."""
    require_tools("make", "gcc", "avr-gcc", "avr-g++", "avr-objcopy", "avr-size",
                  pkg_config=("simavr", "libelf"))
    t0 = time.time()
    proc = subprocess.run(["make", "-C", str(FW), target], capture_output=True, text=True)
    assert path.exists() and path.stat().st_mtime >= t0 - 1, \
        f"make {target} did not write a report:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    data = json.loads(path.read_text())
    data["_make_rc"] = proc.returncode
    data["_log"] = proc.stderr[-4000:]
    return data


@pytest.fixture(scope="module")
def report():
    return _make_report("check", REPORT)


def _check(report, name):
    assert name in report["checks"], f"the harness did not run check {name!r}"
    c = report["checks"][name]
    assert c["ok"], f"{name}: {c['detail']}"


def test_report_has_the_required_keys(report):
    for key in ("isr_avg_cycles", "isr_max_cycles", "ticks", "lost_frames", "flash_bytes",
                "ram_bytes"):
        assert key in report, key
    assert report["isr_avg_cycles"] > 1000     # a real measurement, not a placeholder
    assert report["isr_max_cycles"] >= report["isr_avg_cycles"]


def test_flash_and_ram_within_limits_with_room(report):
    assert 0 < report["flash_bytes"] < 0.5 * 253952
    assert 0 < report["ram_bytes"] < 0.5 * 8192
    _check(report, "size_known")


def test_telemetry_every_tick_for_10_s_without_gaps(report):
    assert report["ticks"] >= 10_000
    assert report["telemetry_frames"] + 2 >= report["ticks"]
    assert report["lost_frames"] == 0 and report["crc_errors"] == 0
    assert report["lost_frames_all_phases"] == 0      # also across loads, trips, restarts
    _check(report, "telemetry_every_tick")
    _check(report, "run_no_trip")


def test_telemetry_run_tick_counts_from_start(report):
    # protocol 2: every run's TELEMETRY carries k since START (0 first), stopped frames
    # the STOPPED marker, over all the session's runs (PIDSMC, restarts, SMC, PID)
    _check(report, "run_tick_counts")


@pytest.mark.parametrize("name", [
    "boot_hello", "boot_valve_safe", "sensor_scaling",
    "start_without_params_rejected",
    "reject_nan", "reject_inf", "reject_out_of_range", "reject_bad_controller",
    "reject_unstable_estimator",
    "reject_inconsistent", "accept_params", "params_ok_flag",
    "reject_keeps_previous_ack", "reject_keeps_previous",
    "start_ok", "params_while_running_busy", "start_while_running_busy",
    "heartbeat_timeout", "restart_ok", "restart_clears_latched",
    "overpressure_vent",
    "position_range_stop", "start_refused_out_of_range",
    "start_before_rail_lo", "rail_lo_trip", "start_refused_rail_lo",
    "start_before_rail_hi", "rail_hi_trip", "start_refused_rail_hi",
    "start_from_rest", "stop_after_start_from_rest",
    "accept_gamma_change",
    "accept_other_model", "start_refused_model_not_compiled", "accept_params_again",
    "start_again", "stop_ack", "stop_valve_safe",
    "wdt_test_bad_magic", "wdt_test_ack", "watchdog_reset",
    "accept_smc", "start_smc", "accept_pid", "start_pid",
])
def test_behaviour(report, name):
    _check(report, name)


@pytest.mark.parametrize("name", [
    "accept_open_params", "open_start_without_program_refused", "reject_bad_excitation",
    "accept_square_wave", "start_open", "open_square_wave", "open_overpressure_vent",
    "accept_params_after_open",
])
def test_open_mode_behaviour(report, name):
    # OPEN: START refused without a program, a bad program rejected naming its field, a
    # square wave from the board with the programmed command in every running frame,
    # and an over-pressure trip that still vents
    _check(report, name)


def test_open_mode_telemetry_every_tick_within_the_budget(report):
    assert report["open_telemetry_frames"] >= 1000 and report["open_lost_frames"] == 0
    assert 0 < report["open_isr_max_cycles"] <= 0.7 * BUDGET


def test_heartbeat_timeout_is_250_ms(report):
    assert 245.0 <= report["heartbeat_trip_ms"] <= 262.0


def test_isr_measurements_are_consistent(report):
    # net (nested UART/ADC interrupts subtracted) <= gross <= budget-scale numbers
    assert report["isr_avg_cycles"] <= report["isr_gross_avg_cycles"]
    assert report["isr_gross_avg_cycles"] <= report["isr_pin_avg_cycles"] + 200
    assert report["pid_isr_avg_cycles"] < report["isr_avg_cycles"]   # PID has no model terms
    # the firmware's own Timer1 measurement (sent in telemetry, nested interrupts included)
    # agrees with the simulator's cycle count of the same ticks
    assert report["fw_reported_isr_avg_cycles"] == pytest.approx(
        report["isr_gross_avg_cycles"], rel=0.03)


def test_pidsmc_isr_worst_case_within_70_percent(report):
    # acceptance: the control interrupt with PIDSMC at most 70 % of the budget at worst
    # (net: the nested UART/ADC interrupts subtracted), over the 12 s run
    assert report["ticks"] >= 10_000
    assert report["isr_max_cycles"] <= 0.7 * BUDGET
    _check(report, "isr_max_budget")


def test_no_tick_overran_the_1_ms_period(report):
    # with the nested interrupts included (gross), no tick of the whole session, not even
    # one that receives a SET_PARAMS frame at full line rate while running, ran into the
    # next Timer1 compare (the firmware's latched OVERRUN flag stays clear)
    assert report["overrun_ticks"] == 0
    assert report["isr_gross_max_cycles"] < BUDGET
    assert report["fw_reported_isr_max_cycles"] < BUDGET
    _check(report, "no_overrun")


def test_pidsmc_isr_average_is_at_most_55_percent_of_the_budget(report):
    # acceptance (issue 11): the control interrupt with PIDSMC and the default estimator at
    # most 55 % of the budget on average (net, over the 12 s run of the paper's
    # trajectory; the old 50 % was given up for the predict-correct estimator); the
    # harness's own check agrees
    assert report["ticks"] >= 10_000
    assert report["estimator"] == P.FIRMWARE_ESTIMATORS[FIRMWARE_ESTIMATOR]
    assert report["isr_avg_cycles"] <= 0.55 * BUDGET
    _check(report, "isr_avg_budget")


def test_the_contracts_differences_stay_timed_and_cheaper(report):
    # the old estimator stays selectable (SET_PARAMS estimator 0): a PIDSMC run with it is
    # timed too, and the predict-correct estimator is the one that costs more
    _check(report, "accept_pidsmc_differences")
    _check(report, "start_pidsmc_differences")
    assert 0 < report["pidsmc_differences_isr_avg_cycles"] < report["isr_avg_cycles"]


def test_tick_profile_names_where_the_cycles_go(report):
    # firmware/tools/profile_tick.py (make -C firmware profile): the harness's PC samples of
    # the PIDSMC interrupt, per function. On an AVR without FPU most of the tick is
    # avr-libc's soft-float routines, and the rest is the tick function and the ISR.
    import sys
    sys.path.insert(0, str(FW / "tools"))
    try:
        import profile_tick
    finally:
        sys.path.pop(0)
    require_tools("avr-nm")
    per, rep = profile_tick.profile(FW / "build" / "pfpa_rig.elf", FW / "build" / "pfpa_sim", 1.0)
    total = sum(per.values())
    assert total > 0 and rep["ticks"] >= 900
    share = {name: n / total for name, n in per.items()}
    soft_float = sum(v for k, v in share.items() if k.startswith(("__mulsf3", "__addsf3",
                                                                   "__subsf3", "__fp_", "fma")))
    assert 0.4 < soft_float < 0.9, share
    assert share.get("pfpa_fw_tick_codes", 0) > 0.05 and share.get("__vector_17", 0) > 0.01
    # nothing outside a known function: the map from addresses to symbols is complete
    assert sum(v for k, v in share.items() if k.startswith("?")) < 0.01



def test_a_pot_rail_trips_within_a_tick_of_the_sample_that_sees_it(report):
    # raw code 0 / 1023 whatever the calibration: the conversions run between ticks, so
    # the first sample of the rail is used (and trips) by the next tick: < 2 ms + a frame
    lo, hi = report["rail_trip_ms"]
    assert 0.0 < lo <= 2.5 and 0.0 < hi <= 2.5


# --- the link under overload (make -C firmware link-check) ------------------------------

LINK_REPORT = FW / "build" / "link_report.json"
LINE_BPS = 1_000_000 / 10      # 8N1 at 1 Mbaud


@pytest.fixture(scope="module")
def link_report():
    return _make_report("link-check", LINK_REPORT)


@pytest.mark.parametrize("name", ["heartbeats_stopped", "heartbeats_running", "noise_running",
                                  "loopback_running"])
def test_overload_degrades_to_counted_drops_never_to_a_reset(link_report, name):
    sc = link_report["scenarios"][name]
    assert sc["no_reset"] == 1                                 # no boot HELLO, no tick reset
    assert 999 <= sc["ticks_per_s_min"] <= sc["ticks_per_s_max"] <= 1001
    assert sc["overrun"] == 0
    # simavr's own timing of the control interrupt agrees: nested UART interrupts included,
    # every tick of the window ends within the 1 ms period
    assert 0 < sc["isr_net_max_cycles"] <= sc["isr_gross_max_cycles"] < 16_000
    assert sc["all_counted"] == 1      # every byte on the line: received, dropped or flushed
    assert sc["valve_safe"] == 1       # vented wherever the run stopped
    assert 0.0 < sc["hello_ms"] <= 10.0 and sc["resumed"] == 1
    assert link_report["checks"][f"stress_{name}"]["ok"]


def test_the_line_rate_scenarios_run_at_line_rate_and_do_overload(link_report):
    for name in ("heartbeats_stopped", "heartbeats_running"):
        sc = link_report["scenarios"][name]
        assert sc["bytes_fed"] >= 0.85 * LINE_BPS * sc["seconds"]
        assert sc["rx_overflow_bytes"] > 0        # an overload, handled by counted drops
    noise = link_report["scenarios"]["noise_running"]
    assert noise["bytes_fed"] >= 10_000


def test_heartbeats_in_a_line_rate_stream_keep_the_run_alive(link_report):
    sc = link_report["scenarios"]["heartbeats_running"]
    assert sc["still_running"] == 1 and sc["hb_trip"] == 0 and sc["rx_frames"] > 0


def test_the_firmware_s_own_output_looped_back_keeps_no_run_alive(link_report):
    sc = link_report["scenarios"]["loopback_running"]
    assert sc["hb_trip"] == 1 and sc["still_running"] == 0
    assert sc["unknown_type_frames"] > 1000            # the echoes, counted as foreign
    assert 245.0 <= link_report["loopback_hb_trip_ms"] <= 265.0
    assert link_report["checks"]["loopback_trips_heartbeat"]["ok"]


def test_the_clean_input_rate_while_pidsmc_runs_is_measured(link_report):
    # the highest swept rate with nothing dropped (documented in docs/firmware.md); above
    # it the drops are counted: the sweep's overflow grows with the rate
    for key, sweep in (("max_clean_heartbeat_rate_Bps", "sweep_heartbeats"),
                       ("max_clean_noise_rate_Bps", "sweep_noise")):
        rows = link_report[sweep]
        best = link_report[key]
        assert best > 0
        assert all(r["rx_overflow_bytes"] == 0 for r in rows if r["rate_Bps"] <= best)
        assert rows[-1]["rx_overflow_bytes"] > 0
