"""Issue #10: the reproductions behave, on their shipped bags, through the replay pipeline;
flag-quality metrics are in the replay report; a small fixed-seed campaign meets the bars."""

from __future__ import annotations

import pytest

from adhesion_sensor.tools.bench_accuracy import sweep_case
from adhesion_sensor.tools.replay_report import build_metrics
from adhesion_sensor.tools.replay_run import replay

_CACHE: dict = {}


def flag_of(bags, settings, name, joint="axle_1_motor_joint") -> dict:
    if name not in _CACHE:
        result = replay(bags / name, settings)
        assert result.pipeline.gate.counts == {}, "shipped bags are clean"
        _CACHE[name] = build_metrics(result.series, result.truth)
    return _CACHE[name][joint]["flag"]


def test_light_engine_steady_pull_never_flags(bags, settings):
    """Reproduction 1: 20 s at constant torque, accelerating at about 1 m/s^2."""
    f = flag_of(bags, settings, "light_engine_pull")
    assert f["scored_time"] > 19.5
    assert f["rises"] == 0 and f["stable_flagged_share"] == 0.0


def test_braking_slide_onto_wet_rail_is_flagged_in_time_and_cleared(bags, settings):
    """Reproduction 2: the flag rises within 100 ms of the truth slope turning negative (it
    was 378 ms), clears within 200 ms of re-adhesion and does not chatter."""
    f = flag_of(bags, settings, "braking_onto_wet")
    assert f["episodes"] == 1 and f["missed"] == 0
    assert f["detection_delay_max"] <= 0.1
    assert f["never_cleared"] == 0 and f["clear_delay_max"] <= 0.2
    assert f["rises"] <= 2 and f["stable_flagged_share"] <= 0.01


def test_wet_to_dry_slip_is_flagged_and_clears_on_dry_rail(bags, settings):
    f = flag_of(bags, settings, "wet_to_dry")
    assert f["episodes"] == 1 and f["missed"] == 0
    assert f["detection_delay_max"] <= 0.1
    assert f["never_cleared"] == 0 and f["clear_delay_max"] <= 0.2
    assert f["rises"] == 1 and f["stable_flagged_share"] == 0.0


@pytest.mark.parametrize("name", ["case1_dry_to_wet", "six_axles"])
def test_abrupt_rail_change_into_a_slip(bags, settings, name):
    """Reproduction 3 (an abrupt change whose new peak is below the demand): the flag may rise
    during the change, ahead of the slip; it stays up through the slip (one rise per axle)
    and flags under 1 % of the stable time."""
    result = replay(bags / name, settings)
    for joint, m in build_metrics(result.series, result.truth).items():
        f = m["flag"]
        assert f["missed"] == 0 and f["rises"] == 1, (joint, f)
        assert f["detection_delay_max"] <= 0.1
        assert f["stable_flagged_share"] <= 0.01, (joint, f["stable_flagged_share"])


def test_notch_wound_down_and_back_up_never_flags(bags, settings):
    """A torque ramp reversed (found by the fleet survey): the lagging load-torque estimate
    fakes a wheel acceleration at the reversal; it used to raise the flag on every axle for
    50 ms. No evidence counts while a torque surge could fake a creep acceleration."""
    result = replay(bags / "notch_reversal", settings)
    for joint, m in build_metrics(result.series, result.truth).items():
        assert m["flag"]["rises"] == 0 and m["flag"]["stable_flagged_share"] == 0.0, joint


def test_a_heavy_trains_noisy_ramp_through_the_peak_is_flagged_in_time():
    """The accuracy sweep's torque ramp through the peak (a train of 4 x the axle load per
    axle, 3 % torque noise): the wheel's noisy acceleration must not ratchet the reference
    above the train's (its falls held to the budget of |mu|'s fall alone took detection from
    91 to 201 ms)."""
    row, = sweep_case("noise 3%", 1000.0, 4096, 0.03, ("smo",))
    assert row["missed"] == 0 and row["flag_delay"] <= 0.15, row
