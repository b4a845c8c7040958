"""The tuning panel's callback (pfpa_blocks.course.tuning), called as the sliders call it."""
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import pfpa_blocks as pb  # noqa: E402
from pfpa_blocks.sim import sampled  # noqa: E402
from pfpa_blocks.course.tuning import Tuning, TuningPanel  # noqa: E402

SHORT = dict(duration=0.6, t_start=0.2)


def test_update_resimulates_and_redraws():
    panel = TuningPanel(Tuning(setting="sampled", **SHORT))
    first = panel.metrics
    line = panel.axes[1].lines[0]
    drawn = np.array(line.get_ydata(), copy=True)
    again = panel.update(lam=40.0)
    assert panel.tuning.lam == 40.0
    # a slower surface tracks differently, and the figure shows the new run
    assert again.rms != first.rms
    assert not np.array_equal(np.asarray(line.get_ydata()), drawn)
    res = sampled.simulate_sampled("pidsmc", gains=pb.PIDSMCGains(lam=40.0),
                                   trajectory=pb.Trajectory(freq_hz=1.0),
                                   sensor_suite="sampled", duration=0.6)
    assert again.rms == pytest.approx(pb.response_metrics(res, t_start=0.2).rms, rel=1e-12)
    assert "RMS" in panel.axes[0].get_title()


@pytest.mark.parametrize("changes", [{"setting": "ideal"}, {"setting": "realistic",
                                                            "estimator": "kalman"},
                                     {"cutoff_hz": 50.0, "ki": 0.0, "kd": 0.0}])
def test_every_setting_and_estimator_runs(changes):
    panel = TuningPanel(Tuning(**SHORT))
    m = panel.update(**changes)
    assert np.isfinite(m.rms) and m.max >= m.rms > 0
    assert panel.result.time[-1] == pytest.approx(0.6)


@pytest.mark.parametrize("changes, name", [({"lam": -1.0}, "lam"),
                                           ({"setting": "rig"}, "setting"),
                                           ({"estimator": "magic"}, "estimator"),
                                           ({"cutoff_hz": 0.0}, "cutoff_hz")])
def test_a_bad_value_names_the_parameter_and_keeps_the_point(changes, name):
    panel = TuningPanel(Tuning(setting="sampled", **SHORT))
    before = panel.tuning
    with pytest.raises(ValueError, match=name):
        panel.update(**changes)
    assert panel.tuning == before


def test_the_widgets_call_the_callback():
    panel = TuningPanel(Tuning(setting="sampled", **SHORT))
    box = panel.widgets()
    controls = {c.description: c for row in box.children[:2] for c in row.children}
    assert set(controls) == {"lambda", "eta", "phi", "K_i", "K_d", "cut-off Hz",
                             "estimator", "setting"}
    controls["eta"].value = 10.0
    assert panel.tuning.eta == pytest.approx(10.0)
    controls["setting"].value = "ideal"
    assert panel.tuning.setting == "ideal" and panel.result.kernel in ("compiled", "python")


def test_an_smc_panel_has_no_pidsmc_sliders_and_a_slider_renders_a_new_figure():
    panel = TuningPanel(Tuning(controller="smc", setting="sampled", **SHORT))
    box = panel.widgets()
    shown = {c.description for row in box.children[:2] for c in row.children}
    assert shown == {"lambda", "eta", "phi", "cut-off Hz", "estimator", "setting"}
    before = panel.image.value
    assert before[:8] == b"\x89PNG\r\n\x1a\n"
    panel.controls["eta"].value = 10.0
    assert panel.tuning.eta == pytest.approx(10.0)
    assert panel.image.value != before and panel.image.value == panel.png


def test_a_slow_setting_says_it_is_busy_before_it_runs(monkeypatch):
    panel = TuningPanel(Tuning(setting="sampled", **SHORT))
    panel.widgets()
    seen = []
    panel.status.observe(lambda change: seen.append(change["new"]), names="value")
    simulate = Tuning.simulate

    def watched(self):   # what the status line says while the run goes on
        seen.append(("running", panel.status.value))
        return simulate(self)
    monkeypatch.setattr(Tuning, "simulate", watched)
    panel.controls["eta"].value = 20.0            # fast: no busy message
    assert ("running", "") in seen
    seen.clear()
    panel.controls["setting"].value = "realistic"
    panel.controls["estimator"].value = "model"   # slow: says so before it runs
    running = [s for s in seen if isinstance(s, tuple)]
    assert running and "model" in running[-1][1] and seen[-1] == ""
