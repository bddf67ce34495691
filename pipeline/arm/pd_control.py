"""Independent-joint PD control of the two-link arm, designed and simulated with python-control
(seed 001, part 7).

Design model (per joint ``j``): the motor and link seen as one inertia with viscous friction,
``J_j q'' + B q' = K i`` with ``J_j`` the diagonal of ``M(q) + N^2 Jm`` at the target
configuration, ``B = N^2 cm`` and ``K = N kt`` (Spong et al., *Robot Modeling and Control*,
§8.2 "independent joint control"). The PD law acts on the position error and the measured
velocity, ``i = Kp (q_ref - q) - Kd q'`` (for a step reference identical to the seed's
``Kp e + Kd e'``, without its derivative kick), giving the closed loop::

    q / q_ref = K Kp / (J s^2 + (B + K Kd) s + K Kp)

Gains are placed for a damping ratio from the overshoot spec and a natural frequency from the
2% settling-time spec, then checked (and, if needed, tightened) with ``control.step_info``.
Optional gravity compensation adds ``G(q) / (N kt)`` to the current; an optional current
limit saturates it.

The nonlinear closed loop (arm, motors, PD, compensation) is a ``control.nlsys`` pair, joined
into one ``nlsys`` (the system ``control.interconnect`` makes of them, which the tests check) and
simulated with ``control.input_output_response``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from pipeline.arm.dynamics import (
    ArmParameters,
    acceleration,
    gravity,
    mass_matrix,
    reflected_inertia,
)
from pipeline.errors import PipelineError


class UnstableDesignError(PipelineError, ValueError):
    """Gains that do not stabilise the (linear) joint loop."""


class SimulationDivergedError(PipelineError, ArithmeticError):
    """The closed-loop simulation left the bounded region (or produced NaN)."""


def damping_for_overshoot(overshoot_pct: float) -> float:
    """Damping ratio of a second-order system with this percent overshoot (1 for 0 %)."""
    if overshoot_pct <= 0:
        return 1.0
    lnos = np.log(overshoot_pct / 100.0)
    return float(-lnos / np.sqrt(np.pi**2 + lnos**2))


def joint_inertias(p: ArmParameters, q) -> np.ndarray:
    """Effective inertia of each joint at configuration ``q``: diagonal of ``M(q) + N^2 Jm``."""
    return np.diag(mass_matrix(p, q)) + reflected_inertia(p)


def joint_plant(J: float, p: ArmParameters) -> control.TransferFunction:
    """``q / i = K / (J s^2 + B s)`` of one joint (design model)."""
    return control.tf([p.N * p.kt], [J, p.N**2 * p.cm, 0.0])


def closed_loop(J: float, p: ArmParameters, Kp: float, Kd: float) -> control.TransferFunction:
    """``q / q_ref`` of the joint under ``i = Kp (q_ref - q) - Kd q'``."""
    P = joint_plant(J, p)
    return Kp * control.feedback(P, control.tf([Kd, Kp], [1.0]))


@dataclass(frozen=True)
class JointDesign:
    Kp: float
    Kd: float
    J: float
    damping: float
    natural_freq: float
    step: dict

    def as_dict(self) -> dict:
        return {
            "Kp": self.Kp,
            "Kd": self.Kd,
            "J": self.J,
            "damping": self.damping,
            "natural_freq_rad_s": self.natural_freq,
            "linear_overshoot_pct": self.step["Overshoot"],
            "linear_settling_time_s": self.step["SettlingTime"],
        }


def check_stable(T: control.TransferFunction, what: str) -> None:
    poles = control.poles(T)
    if not np.all(np.real(poles) < 0):
        raise UnstableDesignError(
            f"{what}: closed-loop poles {np.round(poles, 4).tolist()} are not all in the left half plane"
        )


def design_joint(
    J: float, p: ArmParameters, *, overshoot_pct: float, settling_time_s: float, max_iter: int = 20
) -> JointDesign:
    """PD gains for one joint meeting the specs on the linear design model.

    Pole placement for ``zeta`` (from the overshoot) and ``omega_n = 4 / (zeta Ts)``, then
    ``omega_n`` is raised until ``control.step_info`` reports the settling time met.
    """
    zeta = damping_for_overshoot(overshoot_pct)
    wn = 4.0 / (zeta * settling_time_s)
    K = p.N * p.kt
    B = p.N**2 * p.cm
    for _ in range(max_iter):
        Kp = J * wn**2 / K
        Kd = max(0.0, (2 * zeta * wn * J - B) / K)
        T = closed_loop(J, p, Kp, Kd)
        check_stable(T, "designed joint loop")
        info = control.step_info(T, SettlingTimeThreshold=0.02)
        if info["SettlingTime"] <= settling_time_s and info["Overshoot"] <= overshoot_pct + 1e-9:
            return JointDesign(Kp=float(Kp), Kd=float(Kd), J=float(J), damping=zeta, natural_freq=float(wn), step=info)
        wn *= max(1.05, info["SettlingTime"] / settling_time_s)
    raise UnstableDesignError(
        f"no PD gains met overshoot <= {overshoot_pct}% and settling <= {settling_time_s} s within {max_iter} iterations"
    )


# ------------------------------------------------------------------------------ nonlinear loop

STATES = ["q1", "q2", "w1", "w2"]


def arm_system(p: ArmParameters, *, friction: bool = True, name: str = "arm") -> control.NonlinearIOSystem:
    """The arm with its motors as a ``control.nlsys``: input joint torques, output the state."""

    def update(t, x, u, params):
        return np.concatenate([x[2:], acceleration(p, x[:2], x[2:], u, friction=friction)])

    return control.nlsys(
        update, lambda t, x, u, params: x, inputs=["tau1", "tau2"], outputs=STATES, states=STATES, name=name
    )


def pd_controller(
    p: ArmParameters,
    Kp,
    Kd,
    *,
    gravity_compensation: bool,
    current_limit: float | None = None,
    name: str = "pd",
) -> control.NonlinearIOSystem:
    """Static PD (+ optional gravity compensation, current limit) as a ``control.nlsys``.

    Inputs ``q1, q2, w1, w2, r1, r2``; outputs the joint torques ``tau = N kt i``.
    """
    Kp = np.asarray(Kp, dtype=np.float64)
    Kd = np.asarray(Kd, dtype=np.float64)
    if np.any(Kp <= 0) or np.any(Kd < 0) or not np.all(np.isfinite(np.concatenate([Kp, Kd]))):
        raise UnstableDesignError(
            f"PD gains must be finite with Kp > 0 and Kd >= 0, got Kp={Kp.tolist()}, Kd={Kd.tolist()}"
        )

    def output(t, x, u, params):
        q, w, r = u[0:2], u[2:4], u[4:6]
        i = Kp * (r - q) - Kd * w
        if gravity_compensation:
            i = i + gravity(p, q) / (p.N * p.kt)
        if current_limit is not None:
            i = np.clip(i, -current_limit, current_limit)
        return p.N * p.kt * i

    return control.nlsys(None, output, inputs=["q1", "q2", "w1", "w2", "r1", "r2"], outputs=["tau1", "tau2"], name=name)


def closed_loop_system(p: ArmParameters, controller: control.NonlinearIOSystem, *, friction: bool = True):
    """The arm under ``controller`` as one ``control.nlsys``: input ``r1, r2``, output the state
    and the torques ``tau1, tau2``.

    It is the system ``control.interconnect([arm, controller], ...)`` builds (the controller's
    state inputs on the arm's outputs, its torques on the arm's inputs), written as one update
    and one output that call the two parts' own functions: the interconnection solves its
    connections again at every call, which made up more than half of each simulation's time.
    ``interconnected_system`` builds it the library's way; the tests hold the two equal.
    """
    wiring = (controller.nstates, controller.input_labels, controller.output_labels)
    if wiring != (0, STATES + ["r1", "r2"], ["tau1", "tau2"]):
        raise ValueError(
            "closed_loop_system joins a static controller with inputs q1, q2, w1, w2, r1, r2 and outputs "
            f"tau1, tau2 (such as pd_controller's); got {wiring[0]} states, inputs {wiring[1]}, outputs {wiring[2]}"
        )
    arm = arm_system(p, friction=friction)
    step, torque = arm.updfcn, controller.outfcn

    def update(t, x, r, params):
        return step(t, x, torque(t, None, np.concatenate([x, r]), params), params)

    def output(t, x, r, params):
        return np.concatenate([x, torque(t, None, np.concatenate([x, r]), params)])

    return control.nlsys(
        update, output, inputs=["r1", "r2"], outputs=STATES + ["tau1", "tau2"], states=STATES, name="arm_pd"
    )


def interconnected_system(p: ArmParameters, controller: control.NonlinearIOSystem, *, friction: bool = True):
    """Arm and controller joined by ``control.interconnect`` (connections by signal name);
    input ``r1, r2``. The same system as :func:`closed_loop_system`, more slowly."""
    return control.interconnect(
        [arm_system(p, friction=friction), controller],
        inputs=["r1", "r2"],
        outputs=STATES + ["tau1", "tau2"],
        name="arm_pd",
    )


@dataclass(frozen=True)
class Simulation:
    t: np.ndarray
    q: np.ndarray  # (T, 2)
    w: np.ndarray  # (T, 2)
    tau: np.ndarray  # (T, 2)


def simulate(
    sys, q0, q_ref, *, duration_s: float, dt_s: float, speed_limit: float, rtol: float = 1e-8, atol: float = 1e-10
) -> Simulation:
    """Step response of ``sys`` from rest at ``q0`` to the constant reference ``q_ref``.

    Raises
    ------
    SimulationDivergedError
        On a non-finite state or a joint speed above ``speed_limit`` rad/s.
    """
    t = np.arange(0.0, duration_s + dt_s / 2, dt_s)
    U = np.tile(np.asarray(q_ref, dtype=np.float64)[:, None], (1, len(t)))
    x0 = np.concatenate([np.asarray(q0, dtype=np.float64), [0.0, 0.0]])
    res = control.input_output_response(
        sys, t, U, x0, solve_ivp_method="LSODA", solve_ivp_kwargs={"rtol": rtol, "atol": atol}
    )
    y = np.asarray(res.outputs)
    if not np.all(np.isfinite(y)):
        raise SimulationDivergedError("the closed-loop simulation produced non-finite values")
    peak = float(np.max(np.abs(y[2:4])))
    if peak > speed_limit:
        raise SimulationDivergedError(
            f"a joint reached {peak:.3g} rad/s, above control.speed_limit_rad_s = {speed_limit:g}: the loop diverges"
        )
    return Simulation(t=t, q=y[0:2].T, w=y[2:4].T, tau=y[4:6].T)


# ---------------------------------------------------------------------------------- measures


def step_measures(t: np.ndarray, y: np.ndarray, y0: float, target: float, band: float = 0.02) -> dict:
    """Overshoot (% of the step), 2% settling time about the *target*, final error.

    ``settling_time_s`` is ``None`` when the response never stays inside the band about the
    target (for example when it settles elsewhere).
    """
    step = target - y0
    if abs(step) < 1e-12:
        over = 0.0
        tol = band * max(1e-12, np.max(np.abs(y - target)))
    else:
        beyond = (y - target) * np.sign(step)
        over = max(0.0, float(np.max(beyond)) / abs(step) * 100.0)
        tol = band * abs(step)
    outside = np.abs(y - target) > tol
    if not outside[-1]:
        idx = np.flatnonzero(outside)
        settling = float(t[idx[-1] + 1]) if len(idx) else 0.0
    else:
        settling = None
    return {"overshoot_pct": over, "settling_time_s": settling, "final_error": float(abs(y[-1] - target))}
