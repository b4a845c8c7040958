"""Excitation programs: commands from their definitions, validation, the safety check."""
import numpy as np
import pytest

from pfpa_blocks.sim.excitation import (EXCITATIONS, LFSR_TAPS, PRBS, Chirp, SquareWave,
                                        Staircase, check_excitation, excitation_from_dict,
                                        lfsr_bits)
from pfpa_blocks.model.params import PlantParams


def test_square_wave_is_high_for_the_first_half_period():
    sq = SquareWave(amplitude=0.3, period_s=0.01, offset=0.1)
    u = sq.commands(25)
    assert np.allclose(u[0:5], 0.4) and np.allclose(u[5:10], -0.2)
    assert np.allclose(u[10:15], 0.4) and np.allclose(u[20:25], 0.4)
    assert sq.command(7) == u[7]


def test_staircase_holds_each_level_then_the_last():
    st = Staircase(levels=(0.2, 0.0, -0.5), dwell_s=(0.003, 0.002, 0.001))
    u = st.commands(9)
    assert list(u) == [0.2, 0.2, 0.2, 0.0, 0.0, -0.5, -0.5, -0.5, -0.5]
    assert [st.command(k) for k in range(9)] == list(u)
    assert st.duration_s() == pytest.approx(0.006)


@pytest.mark.parametrize("order", sorted(LFSR_TAPS))
def test_lfsr_is_maximal_length(order):
    period = 2 ** order - 1
    bits = lfsr_bits(order, 1, 2 * period)
    assert np.array_equal(bits[:period], bits[period:])
    assert bits[:period].sum() == 2 ** (order - 1)            # one more 1 than 0
    # every nonzero window of `order` bits occurs exactly once per period
    ext = np.r_[bits[:period], bits[:order]]
    words = {int("".join(map(str, ext[j:j + order])), 2) for j in range(period)}
    assert len(words) == period and 0 not in words


def test_prbs_holds_each_bit_and_depends_on_the_seed():
    a = PRBS(amplitude=0.4, bit_period_s=0.005, seed=7)
    u = a.commands(5 * 40)
    assert set(np.round(u, 12)) == {0.4, -0.4}
    assert np.all(u.reshape(40, 5) == u.reshape(40, 5)[:, :1])
    bits = lfsr_bits(9, 7, 40)
    assert np.array_equal(u[::5] > 0, bits.astype(bool))
    assert not np.array_equal(u, PRBS(amplitude=0.4, bit_period_s=0.005, seed=8).commands(200))


def test_chirp_starts_at_offset_stays_bounded_and_ends_at_offset():
    ch = Chirp(amplitude=0.5, f0_hz=1.0, f1_hz=10.0, duration_s=1.0, offset=0.2)
    u = ch.commands(1500)
    assert u[0] == pytest.approx(0.2)
    assert np.all(np.abs(u - 0.2) <= 0.5 + 1e-12) and np.ptp(u[:1000]) > 0.99
    assert np.all(u[1000:] == 0.2)


@pytest.mark.parametrize("kind", sorted(EXCITATIONS))
def test_dict_round_trip(kind):
    prog = EXCITATIONS[kind]()
    again = excitation_from_dict(prog.to_dict())
    assert again == prog
    assert np.array_equal(again.commands(300), prog.commands(300))


@pytest.mark.parametrize("make, field", [
    (lambda: SquareWave(amplitude=0.8, offset=0.5), "square.amplitude"),
    (lambda: SquareWave(offset=1.5), "square.offset"),
    (lambda: PRBS(seed=0), "prbs.seed"),
    (lambda: PRBS(order=8), "prbs.order"),
    (lambda: Staircase(levels=(0.1, 1.2)), "staircase.levels[1]"),
    (lambda: Staircase(levels=(0.1, 0.2), dwell_s=(1.0,)), "staircase.dwell_s"),
    (lambda: Chirp(f1_hz=600.0), "chirp.f1_hz"),
    (lambda: SquareWave(period_s=0.0015).command(0), "square.period_s/2"),
    (lambda: excitation_from_dict({"kind": "sine"}), "kind"),
])
def test_bad_programs_name_the_field(make, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        make()


def test_check_passes_a_safe_program_and_reports_its_peaks():
    peaks = check_excitation(SquareWave(amplitude=0.5, period_s=1.0), PlantParams(), 1.0)
    assert 0.0 < peaks["x_peak"] < PlantParams().x_max
    assert PlantParams().p_atm < peaks["p_peak"] <= PlantParams().p_tank * (1 + 1e-9)


def test_check_refuses_leaving_the_stroke_naming_the_fields():
    # full supply holds the paper's plant at 25.4 mm (its calibration), beyond 20 mm
    with pytest.raises(ValueError, match=r"square\.amplitude / square\.offset.*20\.00\) mm"):
        check_excitation(SquareWave(amplitude=1.0, period_s=2.0), PlantParams(), 1.0,
                         x_limit=20e-3)
    with pytest.raises(ValueError, match=r"staircase\.levels"):
        check_excitation(Staircase(levels=(0.0, 0.5), dwell_s=0.5), PlantParams(), 1.0,
                         x_limit=15e-3)


def test_check_refuses_a_pressure_limit_naming_the_supply():
    with pytest.raises(ValueError, match=r"plant\.p_tank.*400\.0\] kPa"):
        check_excitation(SquareWave(amplitude=1.0, period_s=2.0), PlantParams(), 1.0,
                         p_limit=400e3)
