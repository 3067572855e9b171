"""Tests of sim.model against model.md §7.1 (items 1, 3–6) and the numbers of §2.3 / §3.3."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.model.robot import (
    DynamicModel,
    PhysicalParams,
    PhysicalParamsError,
    axle_from_com,
    body_rates,
    com_from_axle,
    constraint_matrix,
    identify_from_seed,
    load_physical_params,
    null_space_basis,
    preset,
    wheel_rates,
)


def _random_params(rng: random.Random) -> PhysicalParams:
    return PhysicalParams(wheel_radius_m=rng.uniform(0.05, 0.3), half_track_m=rng.uniform(0.1, 0.5),
                          com_offset_m=rng.uniform(-0.2, 0.2), mass_kg=rng.uniform(20, 300),
                          yaw_inertia_kg_m2=rng.uniform(1, 30),
                          wheel_inertia_kg_m2=rng.uniform(0.01, 1.0))


def test_item1_constraints_annihilate_null_space_basis():
    rng = random.Random(1)
    for _ in range(200):
        p = _random_params(rng)
        phi = rng.uniform(-10, 10)
        assert np.abs(constraint_matrix(phi, p) @ null_space_basis(phi, p)).max() < 1e-12


def test_reduced_model_numbers_of_2_3():
    m = DynamicModel(preset("default"))
    assert m.h1 == pytest.approx(1.304083, abs=1e-6)
    assert m.h2 == pytest.approx(-0.024758, abs=1e-6)
    assert m.coriolis_k == pytest.approx(0.271366, abs=1e-6)
    # (v, ω) form constants of §2.3
    p = m.params
    r, b, d = p.wheel_radius_m, p.half_track_m, p.com_offset_m
    assert p.mass_kg + 2 * p.wheel_inertia_kg_m2 / r**2 == pytest.approx(140.39, abs=5e-3)
    assert (p.yaw_inertia_kg_m2 + p.mass_kg * d**2 + 2 * p.wheel_inertia_kg_m2 * b**2 / r**2
            == pytest.approx(14.286, abs=5e-4))


def test_computed_torque_value_of_3_3():
    m = DynamicModel()
    eta = (2.0, 1.0)
    phidot = m.c * (eta[0] - eta[1])
    tau = m.computed_torque(eta, phidot, (-0.087332, 0.383599))
    assert tau == pytest.approx((-0.064863, 0.385364), abs=2e-6)
    # forward() inverts computed_torque()
    u = m.forward(eta, phidot, tau)
    assert u == pytest.approx((-0.087332, 0.383599), abs=1e-12)
    # C is skew-symmetric: ηᵀCη = 0
    c = m.coriolis_matrix(0.7)
    assert np.allclose(c, -c.T)


def test_item3_reduced_equals_full_constrained_model():
    rng = random.Random(3)
    for _ in range(100):
        p = _random_params(rng)
        p = PhysicalParams(**{**p.as_dict(), "viscous_friction_nm_s": rng.uniform(0, 2)})
        m = DynamicModel(p)
        state = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-7, 7), rng.uniform(-9, 9),
                 rng.uniform(-9, 9), rng.uniform(-10, 10), rng.uniform(-10, 10))
        tau = (rng.uniform(-50, 50), rng.uniform(-50, 50))
        qdot = m.derivative(state, tau)[:5]
        qdd_full, lam = m.full_dynamics(state[:5], qdot, tau)
        qdd_red = m.reduced_acceleration(state, tau)
        assert np.abs(qdd_full - qdd_red).max() < 1e-9 * max(1.0, np.abs(qdd_full).max())
        # the derivative's wheel accelerations are the same q̈ rows
        assert m.derivative(state, tau)[5:] == pytest.approx(tuple(qdd_red[3:]), rel=1e-9,
                                                            abs=1e-9)
        # λ₁: lateral force along +y_b = −λ₁ = m (v ω + d ω̇)
        v, w = m.body_rates(state[5], state[6])
        wdot = m.c * (qdd_red[3] - qdd_red[4])
        assert -lam[0] == pytest.approx(p.mass_kg * (v * w + p.com_offset_m * wdot), rel=1e-9,
                                        abs=1e-9)


def test_item4_energy_conserved_without_torque_or_friction():
    m = DynamicModel(preset("default"))
    state = (0.3, -0.2, 0.4, 0.0, 0.0, 3.0, -1.5)
    e0 = m.kinetic_energy(state)
    for _ in range(10_000):
        state = m.rk4_step(state, (0.0, 0.0), 1e-3)
    assert abs(m.kinetic_energy(state) - e0) / e0 < 1e-8
    # ... and with friction it decays (so the check above can fail)
    mb = DynamicModel(PhysicalParams(viscous_friction_nm_s=0.5))
    s = (0.0, 0.0, 0.0, 0.0, 0.0, 3.0, -1.5)
    for _ in range(1000):
        s = mb.rk4_step(s, (0.0, 0.0), 1e-3)
    assert mb.kinetic_energy(s) < 0.9 * mb.kinetic_energy((0, 0, 0, 0, 0, 3.0, -1.5))


def test_energy_matches_rigid_body_expression():
    m = DynamicModel()
    p = m.params
    state = (0.0, 0.0, 1.1, 0.0, 0.0, 2.5, 0.7)
    dx, dy, dphi, dtr, dtl, _, _ = m.derivative(state, (0.0, 0.0))
    t = 0.5 * p.mass_kg * (dx * dx + dy * dy) + 0.5 * p.yaw_inertia_kg_m2 * dphi**2 \
        + 0.5 * p.wheel_inertia_kg_m2 * (dtr**2 + dtl**2)
    assert m.kinetic_energy(state) == pytest.approx(t, rel=1e-12)


def test_item5_axle_never_slips_sideways_and_g_circles_a():
    m = DynamicModel()
    d = m.params.com_offset_m
    state = (0.0, 0.0, 0.2, 0.0, 0.0, 2.0, 0.5)
    rng = random.Random(5)
    for _ in range(2000):
        tau = (rng.uniform(-20, 20), rng.uniform(-20, 20))
        dx, dy, dphi, *_ = m.derivative(state, tau)
        phi = state[2]
        # velocity of A = velocity of G − d φ̇ (−sin φ, cos φ)
        dxa, dya = dx + d * dphi * math.sin(phi), dy - d * dphi * math.cos(phi)
        assert abs(-dxa * math.sin(phi) + dya * math.cos(phi)) < 1e-12
        state = m.rk4_step(state, tau, 1e-3)
    # prescribed η = (1, −1): kinematics only, turn on the spot; G stays at distance d from A
    x_g, y_g, phi = com_from_axle(1.0, 2.0, 0.3)
    state = (x_g, y_g, phi, 0.0, 0.0, 1.0, -1.0)
    for _ in range(5000):
        dphi = m.derivative(state, (0.0, 0.0))[2]
        h = 1e-3
        # integrate kinematics only (η held)
        state = m.rk4_step(state, m.computed_torque((1.0, -1.0), dphi, (0.0, 0.0)), h)
        state = (*state[:5], 1.0, -1.0)
        x_a, y_a, _ = axle_from_com(state[0], state[1], state[2])
        assert math.hypot(state[0] - 1.0, state[1] - 2.0) == pytest.approx(d, abs=1e-9)
        assert (x_a, y_a) == pytest.approx((1.0, 2.0), abs=1e-9)


def test_kinematic_helpers_round_trip():
    p = preset("seed-literal")
    wr, wl = wheel_rates(0.4, -0.3, p)
    assert body_rates(wr, wl, p) == pytest.approx((0.4, -0.3))
    assert wheel_rates(1.0, 0.0) == pytest.approx((1 / 0.135, 1 / 0.135))
    pose = axle_from_com(*com_from_axle(1.0, -2.0, 4.0, p), p)
    assert pose == pytest.approx((1.0, -2.0, 4.0))


def test_item6_identification_numbers():
    ident = identify_from_seed()
    assert ident.com_from_battery_end_m == pytest.approx(0.4303, abs=5e-5)
    assert ident.com_from_electronics_end_m == pytest.approx(0.4017, abs=5e-5)
    assert ident.electronics_inertia_own[2][2] == pytest.approx(2.9889, abs=1e-4)
    assert ident.battery_inertia_own[2][2] == pytest.approx(2.2995, abs=1e-4)
    assert ident.electronics_inertia_about_com[1][1] == pytest.approx(4.2930, abs=1e-4)
    assert ident.electronics_inertia_about_com[2][2] == pytest.approx(5.1273, abs=1e-4)
    assert ident.battery_inertia_about_com[2][2] == pytest.approx(4.9511, abs=1e-4)
    ip = ident.platform_inertia_about_com
    assert (ip[0][0], ip[1][1], ip[2][2]) == pytest.approx((5.8079, 8.5712, 10.0783), abs=1e-4)
    assert ident.wheel_spin_inertia_kg_m2 == pytest.approx(0.0547, abs=5e-5)
    assert ident.wheel_diametral_inertia_kg_m2 == pytest.approx(0.0286, abs=5e-5)
    assert ident.wheel_inertia_kg_m2 == pytest.approx(0.0947, abs=5e-5)
    assert ident.yaw_inertia_platform_wheels_kg_m2 == pytest.approx(11.373, abs=1e-3)
    assert ident.yaw_inertia_kg_m2 == pytest.approx(12.58, abs=5e-3)
    assert ident.yaw_inertia_about_axle_kg_m2 == pytest.approx(13.25, abs=2e-2)
    assert ident.total_mass_kg == 130.0
    assert ident.reflected_rotor_literal_kg_m2 == pytest.approx(19.89, abs=5e-3)
    assert ident.rotor_literal_implausible
    assert ident.effective_mass_literal_kg == pytest.approx(2319, abs=1)
    assert ident.effective_mass_kg == pytest.approx(140.4, abs=0.05)
    assert ident.rotor_inertia_kg_m2 == pytest.approx(8.0e-5, rel=1e-2)
    # the identified parameters are the default preset (to the rounding of §1.4)
    p = ident.to_params()
    assert p.yaw_inertia_kg_m2 == pytest.approx(preset("default").yaw_inertia_kg_m2, abs=0.05)


def test_identification_literal_radius():
    from powerbot.model.robot import SeedData
    ident = identify_from_seed(SeedData(wheel_radius_m=0.27))
    assert ident.wheel_spin_inertia_kg_m2 == pytest.approx(0.2187, abs=1e-4)
    assert ident.wheel_spin_inertia_kg_m2 + ident.reflected_rotor_literal_kg_m2 == pytest.approx(
        20.110, abs=1e-3)
    assert ident.yaw_inertia_platform_wheels_kg_m2 == pytest.approx(11.537, abs=2e-3)
    assert ident.effective_mass_literal_kg == pytest.approx(682, abs=1)


def test_presets_and_perturbation():
    d, lit = preset("default"), preset("seed-literal")
    assert d.lookahead_m == pytest.approx(0.43)
    assert lit.wheel_radius_m == 0.27 and lit.wheel_inertia_kg_m2 == pytest.approx(20.11)
    p = d.perturbed(1.1, "inertial")
    assert p.mass_kg == pytest.approx(143.0) and p.wheel_radius_m == d.wheel_radius_m
    k = d.perturbed(0.9, "kinematic")
    assert k.half_track_m == pytest.approx(0.2817) and k.mass_kg == d.mass_kg
    a = d.perturbed(1.1)
    assert a.com_offset_m == pytest.approx(0.07887) and a.yaw_inertia_kg_m2 == pytest.approx(13.86)
    assert d.perturbed(1.1, ["gear_ratio"]).gear_ratio == pytest.approx(24.53)
    with pytest.raises(PhysicalParamsError, match="inertia"):
        d.perturbed(1.1, "inertia")
    with pytest.raises(PhysicalParamsError):
        preset("nope")


def test_load_physical_params_from_mapping():
    p = load_physical_params({"preset": "seed-literal", "half_track_m": 0.268},
                             source="etc/sim/x.yaml", mass_kg=120)
    assert (p.wheel_radius_m, p.half_track_m, p.mass_kg) == (0.27, 0.268, 120.0)
    assert load_physical_params({"motor_torque_max_nm": ".inf"}).motor_torque_max_nm == math.inf
    with pytest.raises(PhysicalParamsError, match=r"etc/sim/x\.yaml.*'wheel_radius'"):
        load_physical_params({"wheel_radius": 0.1}, source="etc/sim/x.yaml")
    with pytest.raises(PhysicalParamsError, match=r"etc/sim/x\.yaml.*'mass_kg'.*number"):
        load_physical_params({"mass_kg": "heavy"}, source="etc/sim/x.yaml")
    with pytest.raises(PhysicalParamsError, match=r"etc/sim/x\.yaml.*'mass_kg'"):
        load_physical_params({"mass_kg": -1}, source="etc/sim/x.yaml")


def test_motor_torque_saturation_through_gearbox():
    m = DynamicModel(PhysicalParams(motor_torque_max_nm=2.0, gearbox_efficiency=0.9))
    assert m.motor_to_wheel_torque((5.0, -1.0)) == pytest.approx((0.9 * 22.3 * 2, -0.9 * 22.3))
    assert m.saturate_wheel_torque((100.0, -100.0)) == pytest.approx((40.14, -40.14))
    assert m.wheel_to_motor_torque(m.motor_to_wheel_torque((1.5, -0.5))) == pytest.approx(
        (1.5, -0.5))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(phi=st.floats(-20, 20), w_r=st.floats(-15, 15), w_l=st.floats(-15, 15),
       t_r=st.floats(-100, 100), t_l=st.floats(-100, 100), d=st.floats(-0.3, 0.3))
def test_property_reduced_model_is_the_constrained_model(phi, w_r, w_l, t_r, t_l, d):
    m = DynamicModel(PhysicalParams(com_offset_m=d))
    state = (0.0, 0.0, phi, 0.0, 0.0, w_r, w_l)
    qdot = m.derivative(state, (t_r, t_l))[:5]
    assert np.abs(constraint_matrix(phi, m.params) @ np.array(qdot)).max() < 1e-10
    qdd_full, _ = m.full_dynamics(state[:5], qdot, (t_r, t_l))
    qdd_red = m.reduced_acceleration(state, (t_r, t_l))
    assert np.abs(qdd_full - qdd_red).max() < 1e-9 * max(1.0, np.abs(qdd_full).max())
