"""Stage: arm dynamics and independent-joint PD control (seed 001, part 7).

Scenarios: ``seed_untuned`` (the seed's case, q = (0, 0) to (10, 20) cm, with its gains before
tuning, Kp = 80, Kd = 5, no compensation), ``seed_designed`` (the same move with gains designed
to the config's specs) and ``target_<name>`` for each worksheet target (designed gains). Each
gets a step-response figure ``control_<scenario>.png``; the metrics hold overshoot, 2% settling
time, steady-state error and peak torque per axis.
"""

from __future__ import annotations

import logging
from typing import Literal

from pydantic import Field, field_validator

from pipeline.config import Section
from pipeline.stages.worksheet import ArmConfig, Point2, WorksheetConfig
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    metrics,
    recording,
    upstream,
)

log = logging.getLogger("pipeline")
TIMELINE = "sim_time"

class GainsConfig(Section):
    """PD gains per joint (current per radian, current per radian per second)."""

    Kp: tuple[float, float] = Field((80.0, 80.0))
    Kd: tuple[float, float] = Field((5.0, 5.0))

    @field_validator("Kp")
    @classmethod
    def _kp_positive(cls, v):
        if any(not (k > 0) for k in v):
            raise ValueError(
                f"Kp must be > 0 on both joints (a zero or negative gain does not stabilise), got {list(v)}"
            )
        return v

    @field_validator("Kd")
    @classmethod
    def _kd_nonnegative(cls, v):
        if any(not (k >= 0) for k in v):
            raise ValueError(f"Kd must be >= 0 on both joints (negative damping is unstable), got {list(v)}")
        return v


class ControlConfig(Section):
    """Arm dynamics and independent-joint PD control (seed 001, part 7)."""

    #: ``seed``: its numbers (cm with g = 9.8), reproducing what it reports; ``si``: metres, g = 9.81
    units: Literal["seed", "si"] = "seed"
    M1_kg: float = Field(1.0, gt=0.0, le=1e4)
    M2_kg: float = Field(0.5, gt=0.0, le=1e4)
    #: motor rotor inertia, friction and torque constant, gear ratio (the seed's values)
    Jm: float = Field(0.01, gt=0.0, le=1e4)
    cm: float = Field(0.1, ge=0.0, le=1e4)
    kt: float = Field(10.0, gt=0.0, le=1e4)
    N: float = Field(1.0, gt=0.0, le=1e4)
    #: the seed's gains before tuning
    untuned: GainsConfig = GainsConfig()
    #: design specs on the linear joint loop; 0 % overshoot gives critical damping, which leaves
    #: room for the coupling between the joints in the nonlinear arm
    design_overshoot_pct: float = Field(0.0, ge=0.0, lt=100.0)
    design_settling_time_s: float = Field(0.5, gt=0.0, le=100.0)
    gravity_compensation: bool = True
    #: motor current limit of the designed loops (None: unlimited)
    current_limit_A: float | None = Field(None, gt=0.0)
    #: the seed's case: from q = (0, 0) to (xd, yd)
    seed_target_cm: Point2 = (10.0, 20.0)
    start_q_deg: Point2 = (0.0, 0.0)
    duration_s: float = Field(4.0, gt=0.0, le=600.0)
    dt_s: float = Field(0.002, gt=0.0, le=1.0)
    #: a joint faster than this means the simulation diverged
    speed_limit_rad_s: float = Field(1000.0, gt=0.0)



def scenarios(ctx) -> list[str]:
    """The scenario names: the seed's move untuned and designed, then each worksheet target."""
    return ["seed_untuned", "seed_designed"] + [f"target_{t.name}" for t in ctx.section("worksheet").targets]


STAGE = Stage(
    name="control",
    run="pipeline.stages.control:run",
    config={"control": ControlConfig, "arm": ArmConfig, "worksheet": WorksheetConfig},
    kinds=("worksheet",),
    inputs={"worksheet": upstream("worksheet", "metrics")},
    outputs={
        "figures": deliverable(
            lambda ctx: [f"control_{s}.png" for s in scenarios(ctx)], caption="control.rst", section="001 part 7 control"
        ),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(500),
    work=Work(2.4),  # 2.4 s: five simulations and their figures (benchmarks/README.md)
)


def _settles(t_s: float | None) -> str:
    """A settling time for the log: ``0.414 s``, or ``never`` (outside the band at the end)."""
    return "never (outside the band at the end)" if t_s is None else f"{t_s:.4g} s"


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.arm import plots
    from pipeline.arm.dynamics import parameters_for
    from pipeline.arm.kinematics import forward_kinematics, inverse_kinematics
    from pipeline.arm.scenarios import (
        ScenarioSettings,
        measure,
        run_scenario,
        scenario_list,
    )

    cfg: ControlConfig = job.config["control"]
    arm: ArmConfig = job.config["arm"]
    names = [t.name for t in job.config["worksheet"].targets]
    worksheet = io.read_json(job.inputs.worksheet)
    p = parameters_for(
        cfg.units, L1_cm=arm.L1_cm, L2_cm=arm.L2_cm, M1=cfg.M1_kg, M2=cfg.M2_kg, Jm=cfg.Jm, cm=cfg.cm, kt=cfg.kt, N=cfg.N
    )
    seed_ik = inverse_kinematics(*cfg.seed_target_cm, arm.L1_cm, arm.L2_cm, elbow=arm.elbow, rim_tol=arm.rim_tol_cm)
    if not seed_ik:
        raise ValueError(f"control.seed_target_cm = {list(cfg.seed_target_cm)}: {seed_ik.reason}")
    settings = ScenarioSettings(
        start_q_deg=cfg.start_q_deg, elbow=arm.elbow, rim_tol_cm=arm.rim_tol_cm,
        overshoot_pct=cfg.design_overshoot_pct, settling_time_s=cfg.design_settling_time_s,
        gravity_compensation=cfg.gravity_compensation, current_limit_A=cfg.current_limit_A,
        untuned_Kp=cfg.untuned.Kp, untuned_Kd=cfg.untuned.Kd,
        duration_s=cfg.duration_s, dt_s=cfg.dt_s, speed_limit_rad_s=cfg.speed_limit_rad_s,
    )  # fmt: skip
    unit = "cm"
    torque_unit = "N m" if cfg.units == "si" else "kg cm^2 / s^2"
    metrics = {"units": cfg.units, "torque_unit": torque_unit, "scenarios": {}}
    figures, runs = {}, {}
    for name, target, reason, designed in scenario_list(cfg.seed_target_cm, worksheet, names):
        res, why = (None, reason) if target is None else run_scenario(p, settings, target, designed)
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
        x, y = axes["x"], axes["y"]
        log.info(
            "%s: x settles %s (overshoot %.2f%%), y settles %s (overshoot %.2f%%)",
            name, _settles(x["settling_time_s"]), x["overshoot_pct"], _settles(y["settling_time_s"]), y["overshoot_pct"],
        )  # fmt: skip
        sim = res["sim"]
        xy = forward_kinematics(sim.q, p.L1, p.L2) * p.cm_per_unit
        gains = res["gains"]
        figures[name] = plots.step_response_figure(
            f"{name}: Kp = {np.round(gains['Kp'], 2).tolist()}, Kd = {np.round(gains['Kd'], 2).tolist()}",
            sim.t, xy, target, np.degrees(sim.q), np.degrees(res["q_ref"]), sim.tau, unit, torque_unit,
        )  # fmt: skip
        runs[name] = (res, xy)
    files = dict(zip(["seed_untuned", "seed_designed"] + [f"target_{n}" for n in names], job.outputs.figures))
    for name, fig in figures.items():
        io.write_image(files[name], fig)
    io.write_json(job.outputs.metrics, metrics)
    _record(job, p, runs, cfg.dt_s)


def _record(job, p, runs, dt_s) -> None:
    import numpy as np

    from pipeline import record
    from pipeline.arm.kinematics import elbow_position, forward_kinematics

    with record.recording(job.outputs.rrd, scene=job.scene, stage=job.stage) as rec:
        for name, (res, xy) in runs.items():
            sim = res["sim"]
            base = f"/{job.stage}/{name}"
            step = max(1, int(round(0.02 / dt_s)))
            for j in range(2):
                record.log_series(rec, f"{base}/q{j + 1}", TIMELINE, sim.t, sim.q[:, j], name=f"q{j + 1}")
                record.log_series(rec, f"{base}/q{j + 1}_desired", TIMELINE, sim.t, np.full(len(sim.t), res["q_ref"][j]))
                record.log_series(rec, f"{base}/tau{j + 1}", TIMELINE, sim.t, sim.tau[:, j], name=f"tau{j + 1}")
            record.log_series(rec, f"{base}/x_cm", TIMELINE, sim.t, xy[:, 0], name="x")
            record.log_series(rec, f"{base}/y_cm", TIMELINE, sim.t, xy[:, 1], name="y")
            q = sim.q[::step]
            joints = np.stack([np.zeros_like(q), elbow_position(q, p.L1), forward_kinematics(q, p.L1, p.L2)], axis=1)
            record.log_arm_motion(rec, f"{base}/arm", TIMELINE, sim.t[::step], joints * p.cm_per_unit)
