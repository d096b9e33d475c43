"""Plant physics, paper eqs. (1)-(6): steady creep, Case 2 rate, RK4 convergence, energy."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sim.scenario import load_scenario, parse_scenario
from adhesion_sim.simulation import Simulation
from adhesion_sim.vehicle import Vehicle


def run(scenario):
    return list(Simulation(scenario).run())


def test_case1_steady_creep_mu_is_0_11_on_dry_rail():
    samples = run(load_scenario("case1_dry_to_wet", duration=2.0))
    v = Vehicle()
    quasi_static = v.gear_ratio * 6500.0 / (v.normal_force * v.wheel_radius)
    mu = samples[-1].truth.mu[0]
    assert quasi_static == pytest.approx(0.110, abs=0.001)
    # the wheel also accelerates the train, so slightly less than quasi-static
    assert mu == pytest.approx(0.11, abs=0.002)
    assert 0.0 < samples[-1].truth.creep_speed[0] < 0.3
    assert samples[-1].truth.slope[0] > 0.0, "dry Case 1 runs in the stable creep region"
    assert abs(samples[-1].truth.mu_dot[0]) < 1e-3


def test_case2_mu_grows_linearly_at_the_closed_form_rate():
    samples = run(load_scenario("case2_torque_ramp", duration=3.0))
    v = Vehicle()
    expected = v.gear_ratio * 2000.0 / (v.normal_force * v.wheel_radius)
    t = np.array([s.time for s in samples])
    mu = np.array([s.truth.mu[0] for s in samples])
    sel = t > 0.5
    slope = np.polyfit(t[sel], mu[sel], 1)[0]
    assert slope == pytest.approx(expected, rel=0.02)
    rates = np.array([s.truth.mu_dot[0] for s in samples])[sel]
    assert np.all(np.abs(rates / expected - 1.0) < 0.02)
    # the analytic mu_dot of the truth agrees with differentiating mu
    assert np.allclose(np.gradient(mu, t)[sel][1:-1], rates[1:-1], rtol=1e-3)


def test_rk4_converges_at_fourth_order():
    def final_state(step):
        sc = load_scenario("wet_recovery", duration=1.2, integration_step=step)
        last = list(Simulation(sc).run())[-1].truth
        return np.array([last.motor_speed[0], last.train_speed, last.mu[0]])

    coarse, fine, finest = final_state(4e-4), final_state(2e-4), final_state(1e-4)
    e1, e2 = np.abs(coarse - finest), np.abs(fine - finest)
    # halving the step from the 50 us default changes the state by far less than 1e-6
    default, half = final_state(50e-6), final_state(25e-6)
    assert np.all(np.abs(default - half) < 1e-6 * np.maximum(1.0, np.abs(half)))
    ratio = e1[0] / max(e2[0], 1e-15)
    assert ratio > 8.0, f"error ratio {ratio:.1f} for a halved step: not 4th order"


def test_power_balance_motor_equals_traction_plus_inertia_plus_slip():
    sc = load_scenario("wet_recovery", duration=2.0)
    v = sc.vehicle
    samples = run(sc)
    t = np.array([s.time for s in samples])
    tq = np.array([s.truth.motor_torque[0] for s in samples])
    w = np.array([s.truth.motor_speed[0] for s in samples])
    fs = np.array([s.truth.mu[0] for s in samples]) * v.normal_force
    vt = np.array([s.truth.train_speed for s in samples])
    vs = np.array([s.truth.creep_speed[0] for s in samples])
    motor = np.trapezoid(tq * w, t)
    traction = np.trapezoid(fs * vt, t)
    slip = np.trapezoid(fs * vs, t)
    kinetic = 0.5 * v.motor_inertia * (w[-1] ** 2 - w[0] ** 2)
    assert slip > 0.05 * motor, "the scenario slips: slip loss must be significant"
    assert motor == pytest.approx(traction + slip + kinetic, rel=2e-4)
    # train side, eq. (6): traction = train kinetic energy + drag work
    mass = v.train_mass_per_axle
    drag = np.array([v.davis_drag(x, 1) for x in vt])
    train = 0.5 * mass * (vt[-1] ** 2 - vt[0] ** 2) + np.trapezoid(drag * vt, t)
    assert traction == pytest.approx(train, rel=2e-3)


def test_rail_patch_passes_each_axle_at_train_speed():
    sc = load_scenario("six_axles", duration=3.5)
    samples = run(sc)
    first_blend = []
    for axle in range(sc.n_axles):
        idx = next(k for k, s in enumerate(samples) if "wet" in s.truth.rail_condition[axle])
        first_blend.append(samples[idx].time)
    gaps = np.diff(first_blend[:4])
    speed = samples[0].truth.train_speed
    assert np.allclose(gaps, sc.vehicle.axle_spacing / speed, rtol=0.05)


def test_braking_gives_negative_adhesion():
    sc = parse_scenario({"duration": 1.0, "torque": {"type": "constant", "value": -4000.0}})
    s = run(sc)[-1]
    assert s.truth.creep_speed[0] < 0 and s.truth.mu[0] < 0 and s.truth.load_torque[0] < 0


def test_an_electric_brake_fades_at_standstill_and_never_drives_the_wheel_backwards():
    """A brake torque far beyond the adhesion of leaves locks the wheel within a fraction of a
    second: the drive's brake torque fades below BRAKE_FADE_SPEED of wheel speed, so the wheel
    stops (it used to be driven backwards at tens of m/s) and the published torque is the
    torque applied."""
    from adhesion_sim.plant_kernel import BRAKE_FADE_SPEED
    sc = parse_scenario({"duration": 1.0, "initial_speed": 10.0, "rail": {"initial": "leaves"},
                         "torque": {"type": "constant", "value": -12000.0}})
    samples = run(sc)
    wheel = np.array([s.truth.wheel_speed[0] for s in samples])
    assert wheel.min() > -0.01 and wheel[-1] < BRAKE_FADE_SPEED
    torque = np.array([s.motor_torque[0] for s in samples])
    assert torque[0] == pytest.approx(-12000.0) and abs(torque[-1]) < 12000.0 * 0.5


def _variant(name: str, **changes):
    import yaml

    from adhesion_sim.scenario import SCENARIO_DIR
    data = yaml.safe_load((SCENARIO_DIR / f"{name}.yaml").read_text())
    for key, value in changes.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    return parse_scenario(data, default_name=name)


@pytest.mark.parametrize("scenario", [
    pytest.param(lambda: load_scenario("six_axles"), id="six_axles: patches, timed change"),
    pytest.param(lambda: load_scenario("case1_dry_to_wet"), id="case1: blend"),
    pytest.param(lambda: load_scenario("noisy_sensors"), id="relative noise, encoder"),
    pytest.param(lambda: _variant("wet_recovery", duration=2.0, sensors={
        "stamp_jitter": 1e-4, "torque_noise_rms": 5.0, "delay": 0.002, "seed": 3}),
        id="jitter, rms noise, delay"),
    pytest.param(lambda: _variant("case2_torque_ramp", duration=1.5, sensors={
        "stamp_jitter": 1e-4, "torque_noise_relative": 0.01, "seed": 4}),
        id="jitter, relative noise, a ramp from zero torque"),
    pytest.param(lambda: _variant("braking_onto_wet", duration=3.0, sensors={
        "stamp_jitter": 2e-4, "torque_noise_relative": 0.02, "delay": 0.003, "seed": 5}),
        id="jitter, relative noise, delay, braking from zero torque"),
    pytest.param(lambda: parse_scenario({
        "duration": 1.0, "initial_speed": 5.0,
        "torque": {"type": "steps", "initial": 0.0, "steps": [[0.3, 5000.0], [0.6, 0.0]]},
        "sensors": {"stamp_jitter": 1e-4, "torque_noise_relative": 0.01, "delay": 0.002,
                    "seed": 6}}),
        id="jitter, relative noise, delay, coasting at zero torque (no noise drawn)"),
])
@pytest.mark.slow
def test_block_stepping_gives_the_numbers_of_single_steps(scenario):
    """``Simulation.run`` (open loop: ``step_block``, the offline bags' and the plant node's
    path) yields bit for bit the samples of ``step`` one period at a time: stamps, measured
    values, every ground-truth field, rail labels."""
    from adhesion_sensor.core.interfaces import PLANT_STATE_ARRAYS
    sc = scenario()
    single = Simulation(sc)
    single.skip_unpublished()
    count = 0
    for block_sample in Simulation(sc).run():
        one = single.step()
        count += 1
        assert (one.index, one.time, one.fix) == (block_sample.index, block_sample.time,
                                                  block_sample.fix)
        for name in ("motor_angle", "motor_torque"):
            np.testing.assert_array_equal(getattr(one, name), getattr(block_sample, name))
        for name in PLANT_STATE_ARRAYS:
            np.testing.assert_array_equal(getattr(one.truth, name),
                                          getattr(block_sample.truth, name), err_msg=name)
        assert (one.truth.time, one.truth.train_speed, one.truth.rail_condition) == (
            block_sample.truth.time, block_sample.truth.train_speed,
            block_sample.truth.rail_condition)
    assert single.done and count == single.index - round(sc.publish_from * sc.publish_rate)


def test_peak_cache_gives_the_peaks_of_a_search_over_all_axles():
    """``Plant.peak_at`` keeps peaks per axle; whatever it finds cached, it returns the numbers
    of one grid search over every axle (weights rounded to 0.01), also as axles change
    curve one at a time and when the cache starts afresh."""
    from adhesion_sim import physics
    from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams
    sc = load_scenario("six_axles")
    plant = Simulation(sc).plant
    conditions = ["dry", "wet", "contaminated"]
    rng = np.random.default_rng(5)
    for call in range(40):
        before = [conditions[j] for j in rng.integers(0, 3, sc.n_axles)]
        after = [conditions[j] for j in rng.integers(0, 3, sc.n_axles)]
        weight = np.where(rng.random(sc.n_axles) < 0.5, 1.0, rng.random(sc.n_axles))
        curve = BlendedCurve(CurveParams.for_conditions(sc.adhesion_model, before),
                             CurveParams.for_conditions(sc.adhesion_model, after), weight)
        speed = float(rng.choice([0.0, 5.0, 12.5]))
        if call == 30:
            physics.PEAK_CACHE_SIZE, size = 8, physics.PEAK_CACHE_SIZE
        expected = BlendedCurve(curve.params_from, curve.params_to,
                                np.round(weight, 2)).peak(max(speed, 0.1))[1]
        np.testing.assert_array_equal(plant.peak_at(curve, speed), expected)
    physics.PEAK_CACHE_SIZE = size
    assert len(plant._peak_cache) <= 8 + sc.n_axles


def test_weight_transfer_moves_load_to_the_rear_and_keeps_the_total():
    """Issue #30: with ``vehicle.load_transfer`` the axle loads shift with the total adhesion
    force (N_i = W g + g c_i F / 1000), the total stays n W g, T_L = mu N_i r / R_g, and the
    truth's dT_L/dt is the derivative of its T_L (finite differences)."""
    scenario = load_scenario("weight_transfer_bobo")
    v = scenario.vehicle
    samples = list(Simulation(scenario).run())
    t = np.array([s.truth.time for s in samples])
    mu = np.array([s.truth.mu for s in samples])
    load_torque = np.array([s.truth.load_torque for s in samples])
    loads = load_torque / (mu * v.wheel_radius / v.gear_ratio * v.gravity)    # [kg]
    k = int(np.searchsorted(t, 2.0))                   # steady pull on dry rail
    force = float(np.sum(mu[k] * loads[k]) * v.gravity)
    assert force > 150e3
    assert loads[k].sum() == pytest.approx(4 * v.axle_load, rel=1e-9)
    assert loads[k] == pytest.approx(v.axle_load + np.array(v.load_transfer) * force / 1e3,
                                     rel=1e-9)
    assert loads[k, 0] < loads[k, 1] < loads[k, 2] < loads[k, 3]
    # the same torque on every axle: the unloaded leading axle needs the most adhesion
    assert mu[k, 0] > mu[k, 3] * 1.1
    rate = np.array([s.truth.load_torque_dot for s in samples])
    ramp = slice(5, int(np.searchsorted(t, 0.5)))      # the torque ramp
    assert rate[ramp] == pytest.approx(np.gradient(load_torque, t, axis=0)[ramp], rel=0.02,
                                       abs=50.0)


def test_weight_transfer_patterns_and_bad_values():
    from adhesion_sim.scenario import ScenarioError
    from adhesion_sim.vehicle import weight_transfer
    assert weight_transfer("Bo-Bo", 5.0, 3.3) == pytest.approx((-8.3, -1.7, 1.7, 8.3))
    assert weight_transfer("Co-Co", 4.0, 2.0) == pytest.approx((-6.0, -4.0, -2.0, 2.0, 4.0,
                                                                6.0))
    with pytest.raises(ValueError, match="must sum to 0"):
        Vehicle(load_transfer=(-5.0, 3.0))
    with pytest.raises(ValueError, match="list of finite numbers"):
        Vehicle(load_transfer=(-5.0, float("nan")))
    with pytest.raises(ScenarioError, match=r"vehicle\.load_transfer.*2 values for 4 axles"):
        parse_scenario({"duration": 1.0, "n_axles": 4,
                        "vehicle": {"load_transfer": [-1.0, 1.0]}}, "test")
    # without weight transfer the plant takes its former path (no transfer shares)
    assert Vehicle().transfer_shares(4).size == 0


def test_a_train_slowing_under_its_design_speed_keeps_rk4_stable():
    """The fixed step is chosen for a design speed; Polach's creep ratio grows as 1/v_t, so a
    train at 0.12 m/s meets a curve four times steeper than at 0.5 m/s. The plant shortens its
    step there (``plant_kernel.stable_step``): at the step of 0.5 m/s RK4 would ring at the
    edge of its stability, with mu of the wrong sign and d(mu)/dt of 1e5 1/s."""
    from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams
    v = Vehicle()
    params = CurveParams.for_conditions("polach_steep", ["dry"])
    slope = float(BlendedCurve(params, params, np.ones(1)).slope(np.full(1, 1e-5), 0.5)[0])
    stiffness = v.normal_force * (v.wheel_radius / v.gear_ratio) ** 2 * slope / v.motor_inertia
    samples = run(parse_scenario({
        "duration": 0.3, "initial_speed": 0.12, "adhesion_model": "polach_steep",
        "publish_rate": 2000.0, "integration_step": 1.0 / stiffness,
        "torque": {"type": "constant", "value": 300.0}}))
    t = np.array([s.time for s in samples])
    mu = np.array([s.truth.mu[0] for s in samples])
    rate = np.array([s.truth.mu_dot[0] for s in samples])
    quasi_static = v.gear_ratio * 300.0 / (v.normal_force * v.wheel_radius)
    assert np.all(np.abs(mu / quasi_static - 1.0) < 0.01)
    assert np.max(np.abs(rate)) < 1e-3
    assert np.allclose(np.gradient(mu, t)[1:-1], rate[1:-1], atol=1e-4)


def test_the_truth_rate_of_a_fading_brake_is_the_rate_of_its_mu():
    """While an electric brake fades towards standstill the truth's d(mu)/dt is that of its mu:
    the published torque is the torque as applied, not faded a second time."""
    from adhesion_sim.plant_kernel import BRAKE_FADE_SPEED
    sc = parse_scenario({"duration": 1.0, "initial_speed": 10.0, "rail": {"initial": "leaves"},
                         "torque": {"type": "constant", "value": -12000.0}})
    samples = run(sc)
    t = np.array([s.time for s in samples])
    mu = np.array([s.truth.mu[0] for s in samples])
    rate = np.array([s.truth.mu_dot[0] for s in samples])
    wheel = np.array([s.truth.wheel_speed[0] for s in samples])
    fading = (np.abs(wheel) < BRAKE_FADE_SPEED) & (wheel > 0.01)
    fading[[0, -1]] = False
    assert fading.sum() > 10
    derivative = np.gradient(mu, t)
    scale = np.max(np.abs(derivative[fading]))
    assert np.allclose(rate[fading], derivative[fading], atol=0.02 * scale)
