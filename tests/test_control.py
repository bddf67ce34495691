"""Arm dynamics and PD control: energy, equilibrium, an independent integration, the design."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline.arm.dynamics import coriolis, energy, gravity, mass_matrix, parameters_for
from pipeline.arm.kinematics import inverse_kinematics
from pipeline.arm.pd_control import (
    SimulationDivergedError,
    UnstableDesignError,
    arm_system,
    closed_loop,
    closed_loop_system,
    damping_for_overshoot,
    design_joint,
    interconnected_system,
    pd_controller,
    simulate,
    step_measures,
)

SEED = dict(L1_cm=15.0, L2_cm=15.0, M1=1.0, M2=0.5, Jm=0.01, cm=0.1, kt=10.0, N=1.0)


@pytest.fixture(params=["seed", "si"])
def arm(request):
    return parameters_for(request.param, **SEED)


def test_energy_is_conserved_without_input_or_friction(arm):
    sys = arm_system(arm, friction=False)
    t = np.linspace(0.0, 5.0, 2001)
    x0 = [0.3, 0.5, 0.8, -0.6]
    res = control.input_output_response(
        sys, t, np.zeros((2, len(t))), x0, solve_ivp_method="DOP853", solve_ivp_kwargs={"rtol": 1e-12, "atol": 1e-12}
    )
    x = np.asarray(res.states)
    E = np.array([energy(arm, x[:2, k], x[2:, k]) for k in range(len(t))])
    scale = abs(E[0]) + 0.5 * abs(np.asarray(x0[2:]) @ mass_matrix(arm, x0[:2]) @ np.asarray(x0[2:]))
    assert np.max(np.abs(E - E[0])) / scale <= 1e-6
    # the motion is not trivial: the arm swings through a range of configurations
    assert np.ptp(x[1]) > 0.5


def test_friction_dissipates_energy(arm):
    sys = arm_system(arm, friction=True)
    t = np.linspace(0.0, 2.0, 201)
    res = control.input_output_response(
        sys, t, np.zeros((2, len(t))), [0.3, 0.5, 0.8, -0.6], solve_ivp_kwargs={"rtol": 1e-10}
    )
    x = np.asarray(res.states)
    E = [energy(arm, x[:2, k], x[2:, k]) for k in range(len(t))]
    assert E[-1] < E[0]


def test_coriolis_matches_the_christoffel_symbols_of_m(arm):
    """V = dM/dt q' - 1/2 d/dq (q'^T M q'): the identity that ties V to M (Spong et al. §7.3)."""
    q, qd = np.array([0.4, 1.1]), np.array([0.7, -0.3])
    eps = 1e-6
    Mdot = (mass_matrix(arm, q + eps * qd) - mass_matrix(arm, q - eps * qd)) / (2 * eps)
    grad = np.array(
        [
            (qd @ mass_matrix(arm, q + eps * e) @ qd - qd @ mass_matrix(arm, q - eps * e) @ qd) / (2 * eps)
            for e in np.eye(2)
        ]
    )
    np.testing.assert_allclose(coriolis(arm, q, qd), Mdot @ qd - 0.5 * grad, rtol=1e-6, atol=1e-9 * np.abs(Mdot).max())


def test_gravity_is_the_gradient_of_the_potential(arm):
    q, eps = np.array([0.4, 1.1]), 1e-6
    pot = lambda q: energy(arm, q, [0.0, 0.0])  # noqa: E731
    grad = np.array([(pot(q + eps * e) - pot(q - eps * e)) / (2 * eps) for e in np.eye(2)])
    np.testing.assert_allclose(gravity(arm, q), grad, rtol=1e-6)


def test_gravity_compensation_holds_any_pose(arm):
    q0 = np.array([0.6, -0.9])
    held = simulate(
        closed_loop_system(arm, pd_controller(arm, [1.0, 1.0], [0.1, 0.1], gravity_compensation=True)),
        q0,
        q0,
        duration_s=2.0,
        dt_s=0.01,
        speed_limit=1e3,
    )
    assert np.max(np.abs(held.q - q0)) < 1e-8
    sags = simulate(
        closed_loop_system(arm, pd_controller(arm, [1.0, 1.0], [0.1, 0.1], gravity_compensation=False)),
        q0,
        q0,
        duration_s=2.0,
        dt_s=0.01,
        speed_limit=1e3,
    )
    assert np.max(np.abs(sags.q - q0)) > 1e-3


def _independent_rhs(units):
    """The seed's equations written out here again (actual state, per-joint friction), for SciPy."""
    L = 15.0 if units == "seed" else 0.15
    g = 9.8 if units == "seed" else 9.81
    M1, M2, Jm, cm, kt = 1.0, 0.5, 0.01, 0.1, 10.0
    Kp, Kd = np.array([80.0, 60.0]), np.array([5.0, 4.0])

    def rhs(t, x, qr):
        q1, q2, w1, w2 = x
        c2, s2 = np.cos(q2), np.sin(q2)
        M = np.array(
            [
                [(M1 + M2) * L**2 + M2 * L**2 + 2 * M2 * L * L * c2, M2 * L**2 + M2 * L * L * c2],
                [M2 * L**2 + M2 * L * L * c2, M2 * L**2],
            ]
        ) + Jm * np.eye(2)
        V = np.array([-M2 * L * L * (2 * w1 * w2 + w2**2) * s2, M2 * L * L * w1**2 * s2])
        G = np.array([(M1 + M2) * g * L * np.cos(q1) + M2 * g * L * np.cos(q1 + q2), M2 * g * L * np.cos(q1 + q2)])
        i = Kp * (qr - x[:2]) - Kd * x[2:]
        acc = np.linalg.solve(M, kt * i - V - G - cm * x[2:])
        return [w1, w2, acc[0], acc[1]]

    return rhs, Kp, Kd


@pytest.mark.parametrize("units", ["seed", "si"])
def test_closed_loop_matches_an_independent_solve_ivp(units):
    p = parameters_for(units, **SEED)
    rhs, Kp, Kd = _independent_rhs(units)
    qr = np.array([0.5, 1.2])
    sim = simulate(
        closed_loop_system(p, pd_controller(p, Kp, Kd, gravity_compensation=False)),
        [0.0, 0.0],
        qr,
        duration_s=3.0,
        dt_s=0.01,
        speed_limit=1e4,
        rtol=1e-10,
        atol=1e-12,
    )
    ref = solve_ivp(
        rhs, (0.0, 3.0), [0.0, 0.0, 0.0, 0.0], t_eval=sim.t, args=(qr,), method="DOP853", rtol=1e-11, atol=1e-12
    )
    np.testing.assert_allclose(sim.q, ref.y[:2].T, atol=1e-6)
    np.testing.assert_allclose(
        sim.tau, (Kp * (qr - ref.y[:2].T) - Kd * ref.y[2:].T) * 10.0, atol=1e-4 * np.abs(sim.tau).max()
    )


@pytest.mark.parametrize("overshoot, settling", [(0.0, 0.5), (2.0, 1.0), (10.0, 0.3)])
def test_linear_design_meets_its_specs_in_step_info(overshoot, settling):
    p = parameters_for("seed", **SEED)
    d = design_joint(475.0, p, overshoot_pct=overshoot, settling_time_s=settling)
    T = closed_loop(475.0, p, d.Kp, d.Kd)
    info = control.step_info(T, SettlingTimeThreshold=0.02)
    assert info["SettlingTime"] <= settling
    assert info["Overshoot"] <= overshoot + 1e-6
    # closed form of the loop: K Kp / (J s^2 + (B + K Kd) s + K Kp)
    num, den = control.tfdata(T)
    den = np.asarray(den).ravel()
    np.testing.assert_allclose(den / den[0], [1.0, (0.1 + 10 * d.Kd) / 475.0, 10 * d.Kp / 475.0], rtol=1e-9)


def test_damping_for_overshoot_inverts_the_second_order_formula():
    for os in (1.0, 5.0, 20.0):
        z = damping_for_overshoot(os)
        assert 100 * np.exp(-z * np.pi / np.sqrt(1 - z**2)) == pytest.approx(os)


def test_bad_gains_and_parameters_are_refused():
    p = parameters_for("seed", **SEED)
    with pytest.raises(UnstableDesignError, match="Kp > 0"):
        pd_controller(p, [0.0, 1.0], [1.0, 1.0], gravity_compensation=False)
    with pytest.raises(UnstableDesignError, match="Kd"):
        pd_controller(p, [1.0, 1.0], [-1.0, 1.0], gravity_compensation=False)
    with pytest.raises(ValueError, match="M2 must be positive"):
        parameters_for("seed", **{**SEED, "M2": 0.0})
    with pytest.raises(ValueError, match="L1 must be positive"):
        parameters_for("si", **{**SEED, "L1_cm": -1.0})


def test_divergence_is_reported():
    p = parameters_for("seed", **SEED)
    sys = closed_loop_system(p, pd_controller(p, [80.0, 80.0], [5.0, 5.0], gravity_compensation=False))
    q = inverse_kinematics(10.0, 20.0, 15.0, 15.0).q
    with pytest.raises(SimulationDivergedError, match="speed_limit"):
        simulate(sys, [0.0, 0.0], q, duration_s=2.0, dt_s=0.01, speed_limit=0.1)


def test_step_measures_on_a_known_response():
    t = np.linspace(0, 10, 10001)
    zeta, wn = 0.5, 2.0
    y = 1 - np.exp(-zeta * wn * t) * (
        np.cos(wn * np.sqrt(1 - zeta**2) * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wn * np.sqrt(1 - zeta**2) * t)
    )
    m = step_measures(t, y, 0.0, 1.0)
    info = control.step_info(control.tf([wn**2], [1, 2 * zeta * wn, wn**2]), SettlingTimeThreshold=0.02)
    assert m["overshoot_pct"] == pytest.approx(info["Overshoot"], rel=1e-3)
    assert m["settling_time_s"] == pytest.approx(info["SettlingTime"], abs=0.01)


@pytest.mark.parametrize("compensation, limit", [(False, None), (True, 0.5)])
def test_closed_loop_is_the_interconnection_of_its_parts(arm, compensation, limit):
    """The one-system closed loop against python-control's own interconnection of the arm and
    the controller, on a move that saturates the current where a limit is set."""
    ctrl = pd_controller(arm, [80.0, 60.0], [5.0, 4.0], gravity_compensation=compensation, current_limit=limit)
    kw = dict(duration_s=1.5, dt_s=0.005, speed_limit=1e4)
    qr = [0.5, 1.2]
    ours = simulate(closed_loop_system(arm, ctrl), [0.1, -0.2], qr, **kw)
    library = simulate(interconnected_system(arm, ctrl), [0.1, -0.2], qr, **kw)
    if limit is not None:  # the limit is reached, so the saturation is exercised
        assert np.max(np.abs(library.tau)) == pytest.approx(arm.N * arm.kt * limit)
    for a, b in ((ours.q, library.q), (ours.w, library.w), (ours.tau, library.tau)):
        np.testing.assert_array_equal(a, b)  # the same arithmetic in the same order


def test_the_closed_loop_refuses_a_controller_it_cannot_wire(arm):
    """The one-system loop wires the controller by position, so it checks the controller's
    signals first (``control.interconnect`` would wire them by name)."""
    swapped = control.nlsys(
        None, lambda t, x, u, params: u[:2], inputs=["r1", "r2", "q1", "q2", "w1", "w2"], outputs=["tau1", "tau2"]
    )
    with pytest.raises(ValueError, match="inputs q1, q2, w1, w2, r1, r2"):
        closed_loop_system(arm, swapped)
    dynamic = control.nlsys(
        lambda t, x, u, params: -x, lambda t, x, u, params: u[:2], states=1,
        inputs=["q1", "q2", "w1", "w2", "r1", "r2"], outputs=["tau1", "tau2"],
    )  # fmt: skip
    with pytest.raises(ValueError, match="1 states"):
        closed_loop_system(arm, dynamic)


@pytest.mark.parametrize(
    "signal",
    [
        lambda t: 750000.0 * np.exp(-5 * t) - 5000.0,  # the longest labels before powers of ten
        lambda t: -0.00025 * np.exp(-3 * t),  # and before them on the small side
        lambda t: -12.5 + 0.01 * (1 - np.exp(-3 * t)),  # a coordinate that barely moves
        lambda t: -0.125 + 1e-4 * (1 - np.exp(-3 * t)),  # the same in metres
        lambda t: 12345.0 + 1e-3 * t,  # nearly constant: matplotlib adds an offset text
        lambda t: 3e7 * np.cos(t),  # powers of ten
    ],
)
def test_the_step_figure_keeps_every_label_inside_its_own_place(signal):
    """The step-response figure's axes have fixed margins instead of ``tight_layout``: every
    axes, with its tick labels, axis label and offset text, lies inside the figure and clear of
    the other axes and of the title, whatever the positions, angles and torques (each panel is
    given the signal, and its negation)."""
    from pipeline.arm.plots import step_response_plot

    t = np.arange(0.0, 4.0005, 0.002)
    both = np.stack([signal(t), -signal(t)], axis=1)
    title = "target_a_long_target_name: Kp = [1234.57, 78.9], Kd = [12.35, 4.56]"
    fig = step_response_plot(title, t, both, both[-1], both, both[-1], both, "cm", "kg cm^2 / s^2")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes] + [fig._suptitle.get_window_extent(renderer)]
    for box in boxes:
        assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= fig.bbox.x1 and box.y1 <= fig.bbox.y1, box
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i].overlaps(boxes[j]), (i, j, boxes[i], boxes[j])
