"""Stage: arm dynamics and independent-joint PD control (seed 001, part 7).

Scenarios: ``seed_untuned`` (the seed's case, q = (0, 0) to (10, 20) cm, with its gains before
tuning, Kp = 80, Kd = 5, no compensation), ``seed_designed`` (the same move with gains designed
to the config's specs) and ``target_<name>`` for each worksheet target (designed gains). Each
gets a step-response figure ``control_<scenario>.png``; the metrics hold overshoot, 2% settling
time, steady-state error and peak torque per axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import io, plots, record
from pipeline.config import ArmConfig, ControlConfig, parse_slice
from pipeline.dynamics import parameters_for
from pipeline.kinematics import elbow_position, forward_kinematics, inverse_kinematics
from pipeline.pd_control import (
    closed_loop_system,
    design_joint,
    joint_inertias,
    pd_controller,
    simulate,
    step_measures,
)
from pipeline.stages._cli import log, parser, run

STAGE = "control"
TIMELINE = "sim_time"


def path_inertias(p, q0, qf, n: int = 21) -> np.ndarray:
    """Largest effective inertia of each joint along the joint-space path q0 -> qf."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.max([joint_inertias(p, q) for q in q0 + s * (qf - q0)], axis=0)


def scenario_list(cfg: ControlConfig, worksheet: dict, names: list[str]):
    """(name, target_cm or None, reason, designed?) for every scenario, in order."""
    out = [("seed_untuned", cfg.seed_target_cm, "ok", False), ("seed_designed", cfg.seed_target_cm, "ok", True)]
    for name in names:
        t = worksheet.get("targets", {}).get(name)
        if t is None or "sheet_cm" not in t:
            out.append((f"target_{name}", None, (t or {}).get("reason", "not detected on the worksheet"), True))
        else:
            out.append((f"target_{name}", tuple(t["sheet_cm"]), "ok", True))
    return out


def run_scenario(p, cfg: ControlConfig, arm: ArmConfig, target_cm, designed: bool):
    unit = 1.0 / p.cm_per_unit
    xd, yd = target_cm[0] * unit, target_cm[1] * unit
    sol = inverse_kinematics(xd, yd, p.L1, p.L2, elbow=arm.elbow, rim_tol=arm.rim_tol_cm * unit)
    if not sol:
        return None, sol.reason
    q0 = np.radians(cfg.start_q_deg)
    if designed:
        J = path_inertias(p, q0, sol.q)
        designs = [
            design_joint(Jj, p, overshoot_pct=cfg.design_overshoot_pct, settling_time_s=cfg.design_settling_time_s)
            for Jj in J
        ]
        Kp, Kd = [d.Kp for d in designs], [d.Kd for d in designs]
        ctrl = pd_controller(
            p, Kp, Kd, gravity_compensation=cfg.gravity_compensation, current_limit=cfg.current_limit_A
        )
        linear = [d.as_dict() for d in designs]
    else:
        Kp, Kd = list(cfg.untuned.Kp), list(cfg.untuned.Kd)
        ctrl = pd_controller(p, Kp, Kd, gravity_compensation=False)
        linear = None
    sim = simulate(
        closed_loop_system(p, ctrl),
        q0,
        sol.q,
        duration_s=cfg.duration_s,
        dt_s=cfg.dt_s,
        speed_limit=cfg.speed_limit_rad_s,
    )
    return {
        "q_ref": sol.q,
        "q0": q0,
        "sim": sim,
        "gains": {"Kp": Kp, "Kd": Kd},
        "linear_design": linear,
        "gravity_compensation": bool(designed and cfg.gravity_compensation),
    }, "ok"


def measure(p, res, target_cm) -> dict:
    sim = res["sim"]
    xy_cm = forward_kinematics(sim.q, p.L1, p.L2) * p.cm_per_unit
    start_cm = forward_kinematics(res["q0"], p.L1, p.L2) * p.cm_per_unit
    axes = {}
    for k, axis in enumerate(("x", "y")):
        m = step_measures(sim.t, xy_cm[:, k], start_cm[k], target_cm[k])
        axes[axis] = {
            "overshoot_pct": m["overshoot_pct"],
            "settling_time_s": m["settling_time_s"],
            "steady_state_error_cm": m["final_error"],
            "peak_torque": float(np.max(np.abs(sim.tau[:, k]))),
        }
    return axes


def main(args) -> None:
    cfg: ControlConfig = parse_slice(ControlConfig, args.params, STAGE)
    arm: ArmConfig = parse_slice(ArmConfig, args.arm, "arm")
    worksheet = io.read_json(args.worksheet)
    names = [n for n in args.targets.split(",") if n]
    p = parameters_for(
        cfg.units,
        L1_cm=arm.L1_cm,
        L2_cm=arm.L2_cm,
        M1=cfg.M1_kg,
        M2=cfg.M2_kg,
        Jm=cfg.Jm,
        cm=cfg.cm,
        kt=cfg.kt,
        N=cfg.N,
    )
    seed_ik = inverse_kinematics(*cfg.seed_target_cm, arm.L1_cm, arm.L2_cm, elbow=arm.elbow, rim_tol=arm.rim_tol_cm)
    if not seed_ik:
        raise ValueError(f"control.seed_target_cm = {list(cfg.seed_target_cm)}: {seed_ik.reason}")
    unit = "cm"
    torque_unit = "N m" if cfg.units == "si" else "kg cm^2 / s^2"
    metrics = {"units": cfg.units, "torque_unit": torque_unit, "scenarios": {}}
    figures, runs = {}, {}
    for name, target, reason, designed in scenario_list(cfg, worksheet, names):
        if target is None:
            res, why = None, reason
        else:
            res, why = run_scenario(p, cfg, arm, target, designed)
        if res is None:
            log.info("%s: refused (%s)", name, why)
            metrics["scenarios"][name] = {"status": "refused", "reason": why}
            figures[name] = plots.message_figure(name, f"refused: {why}")
            continue
        axes = measure(p, res, target)
        metrics["scenarios"][name] = {
            "status": "ok",
            "target_cm": list(target),
            "gains": res["gains"],
            "gravity_compensation": res["gravity_compensation"],
            "linear_design": res["linear_design"],
            **axes,
        }
        log.info(
            "%s: x settles %s s (overshoot %.2f%%), y settles %s s (overshoot %.2f%%)",
            name,
            axes["x"]["settling_time_s"],
            axes["x"]["overshoot_pct"],
            axes["y"]["settling_time_s"],
            axes["y"]["overshoot_pct"],
        )
        sim = res["sim"]
        xy = forward_kinematics(sim.q, p.L1, p.L2) * p.cm_per_unit
        figures[name] = plots.step_response_figure(
            f"{name}: Kp = {np.round(res['gains']['Kp'], 2).tolist()}, Kd = {np.round(res['gains']['Kd'], 2).tolist()}",
            sim.t,
            xy,
            target,
            np.degrees(sim.q),
            np.degrees(res["q_ref"]),
            sim.tau,
            unit,
            torque_unit,
        )
        runs[name] = (res, xy)

    out = Path(args.out_dir)
    for name, fig in figures.items():
        io.write_image(out / f"control_{name}.png", fig)
    io.write_json(args.out_metrics, metrics)
    with record.recording(args.recording, scene=args.scene, stage=STAGE) as rec:
        for name, (res, xy) in runs.items():
            sim = res["sim"]
            base = f"/{STAGE}/{name}"
            step = max(1, int(round(0.02 / cfg.dt_s)))
            for j in range(2):
                record.log_series(rec, f"{base}/q{j + 1}", TIMELINE, sim.t, sim.q[:, j], name=f"q{j + 1}")
                record.log_series(
                    rec, f"{base}/q{j + 1}_desired", TIMELINE, sim.t, np.full(len(sim.t), res["q_ref"][j])
                )
                record.log_series(rec, f"{base}/tau{j + 1}", TIMELINE, sim.t, sim.tau[:, j], name=f"tau{j + 1}")
            record.log_series(rec, f"{base}/x_cm", TIMELINE, sim.t, xy[:, 0], name="x")
            record.log_series(rec, f"{base}/y_cm", TIMELINE, sim.t, xy[:, 1], name="y")
            q = sim.q[::step]
            joints = (
                np.stack([np.zeros_like(q), elbow_position(q, p.L1), forward_kinematics(q, p.L1, p.L2)], axis=1)
                * p.cm_per_unit
            )
            record.log_arm_motion(rec, f"{base}/arm", TIMELINE, sim.t[::step], joints)


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--arm", required=True)
    p.add_argument("--worksheet", required=True, help="the worksheet stage's metrics (targets in sheet cm)")
    p.add_argument("--targets", required=True)
    p.add_argument("--out-dir", required=True)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    names = ["seed_untuned", "seed_designed"] + [f"target_{t}" for t in args.targets.split(",") if t]
    outs = [Path(args.out_dir) / f"control_{n}.png" for n in names]
    run(STAGE, main, args, outs + [Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
