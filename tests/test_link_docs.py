"""The link's numbers in the docs are the committed measurements', and those meet issue 26.

``firmware/measurements/`` holds the reports of ``make -C firmware check`` and
``link-check`` for the committed firmware (``make -C firmware measurements`` writes them
and rewrites the docs' generated sections with ``firmware/tools/link_docs.py``).
``tests/test_firmware_simavr.py`` checks that a fresh run of the same firmware reproduces
them; here, without the toolchain: the docs hold what the script writes from them, and
the measured numbers meet the acceptance.
"""
import importlib.util
from pathlib import Path

import pytest

from pfpa_blocks.rig import protocol as P

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("link_docs", ROOT / "firmware" / "tools" /
                                               "link_docs.py")
link_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(link_docs)


@pytest.fixture(scope="module")
def reports():
    return link_docs.load()


def test_the_docs_hold_the_sections_generated_from_the_measurements(reports):
    link, check = reports
    for path, section in ((link_docs.FIRMWARE_DOC, link_docs.firmware_section(link, check)),
                          (link_docs.PROTOCOL_DOC, link_docs.protocol_section(link))):
        assert section in path.read_text(), \
            f"{path.name} is out of date: run python firmware/tools/link_docs.py"


def test_the_sections_print_the_measured_values(reports):
    # the generator reads the report (not a copy of a number): a changed value shows
    link, check = reports
    text = link_docs.firmware_section(link, check)
    assert f"{link['worst_gross_tick_cycles']:,} cycles" in text
    changed = dict(link, worst_gross_tick_cycles=link["worst_gross_tick_cycles"] + 1)
    assert link_docs.firmware_section(changed, check) != text
    noise = link["noise_half_rate_heartbeats"]
    assert f"{noise['heartbeats_decoded']} of {noise['heartbeats_sent']} heartbeats" in text


def test_the_measured_link_meets_issue_26(reports):
    link, _ = reports
    assert link["line_cycles_per_byte"] == P.F_CPU * 10 // P.BAUD      # 8N1 at 1 MBd
    cal = link["calibration_refused"]
    assert cal["ok"] == 1 and cal["result"] == P.ACK_RESULTS["INCONSISTENT"]
    assert P.SET_PARAMS_FIELDS[cal["field"]].name == "pos_gain"
    sc = link["scenarios"]
    ls, hb = sc["flood_link_status_33k"], sc["flood_heartbeats_33k"]
    assert ls["rate_Bps"] == hb["rate_Bps"] == 33000
    assert ls["telemetry_lost"] <= hb["telemetry_lost"] and ls["link_status_replies"] > 0
    assert ls["resumed"] == 1 and 0 < ls["hello_ms"] <= 10.0
    noise = link["noise_half_rate_heartbeats"]
    assert noise["rate_Bps"] == P.BAUD // 10 // 2
    assert noise["heartbeats_sent"] >= 70
    assert noise["heartbeats_decoded"] >= 0.9 * noise["heartbeats_sent"]
    assert noise["hb_trip"] == 0 and noise["still_running"] == 1
    worst = max([s["isr_gross_max_cycles"] for s in sc.values()]
                + [noise["isr_gross_max_cycles"]])
    assert worst == link["worst_gross_tick_cycles"] <= 0.95 * P.F_CPU / P.TICK_HZ
    assert link["resets"] == 0 and link["uart_hw_overruns"] == 0
    assert all(s["all_counted"] == 1 and s["no_reset"] == 1 for s in sc.values())
    assert noise["all_counted"] == 1 and noise["no_reset"] == 1
    inj = link["overrun_injection"]
    assert inj["overrun_errors"] == 1 and inj["overrun_flag"] == 1
    assert link["all_passed"] is True


def test_the_measured_tick_keeps_its_budget(reports):
    _, check = reports
    budget = P.F_CPU / P.TICK_HZ
    assert check["isr_avg_cycles"] <= 0.55 * budget and check["isr_max_cycles"] <= 0.7 * budget
    assert check["overrun_ticks"] == 0 and check["lost_frames_all_phases"] == 0
    assert check["telemetry_frames"] + 2 >= check["ticks"] >= 10_000
    assert check["all_passed"] is True
