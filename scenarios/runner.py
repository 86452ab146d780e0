"""Wire a scenario together: plant + controller (+ residual model), run the loop, record.

The one place where twin/ and control/ meet. Every control period:
    state = plant state -> controller.step(state, reference) -> plant.apply(cmd); plant.advance(dt)
and one telemetry row is appended. The run ends at the duration, when the goal is
reached, on a rollover, on divergence (``PlantDivergedError``) or on Ctrl-C; in every case
the files written so far are a valid record (summary.json says ``interrupted``/``error``).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.config import ControllerConfig
from control.controller import Diagnostics, SkiStuntController
from control.params import TruckParams
from control.residual import ResidualModel
from control.turns import usable_roll_band
from control.types import RollBand
from scenarios import metrics, plots, recording, results
from scenarios.spec import (
    PRESET_KEY,
    ScenarioError,
    ScenarioSpec,
    controller_config,
    controller_reference,
    obstacles,
    ramp,
    start_pose,
)
from twin.interface import Command, Plant, PlantDivergedError, TruckState


@dataclass(frozen=True)
class RunOptions:
    plant: str
    seed: int
    out_dir: Path
    rerun: str = "off"
    use_cbf: bool = True
    use_gp: bool = True
    gp_path: Path | None = None
    gp_posterior: str | None = None  # learning.predictor / learning.sparse mode; None: the plant's default
    progress: bool = False
    plots: bool = True


@dataclass(frozen=True)
class RunRecord:
    summary: dict[str, Any]
    out_dir: Path
    success: bool
    trajectory: dict[str, np.ndarray]


def make_plant(spec: ScenarioSpec, plant_name: str) -> Plant:
    """Plant from the spec (the twin is imported only when asked for: it needs MuJoCo)."""
    obs = obstacles(spec)
    if plant_name == "analytic":
        from twin.analytic import AnalyticPlant, AnalyticPlantConfig

        cfg = AnalyticPlantConfig(
            training_wheel=spec.analytic.training_wheel, unmodeled=spec.analytic.unmodeled
        )
        return AnalyticPlant(cfg, obs)
    from twin.mujoco_twin import TruckTwin, TwinConfig

    r = ramp(spec)
    return TruckTwin(TwinConfig(**spec.twin.twin_config_kwargs()), obstacles=obs, ramps=[r] if r else [])


def nominal_params(plant_name: str) -> TruckParams:
    """The controller's nominal model: the paper's J_t = 1 against the analytic plant (its
    own mismatch), Table I (J_t = 1.35) against the twin (DESIGN 2 item 7)."""
    return TruckParams.paper_nominal() if plant_name == "analytic" else TruckParams.paper_table1()


def load_residual(plant_name: str, options: RunOptions) -> ResidualModel | None:
    if not options.use_gp:
        return None
    from scenarios.gp_adapter import residual_for_plant

    return residual_for_plant(plant_name, options.gp_path, options.gp_posterior)


@dataclass(frozen=True)
class BandChoice:
    """The roll band a run uses: the scenario's, what the plant allows, the result."""

    scenario: RollBand
    physical: RollBand | None
    used: RollBand

    @property
    def narrowed(self) -> bool:
        return self.used != self.scenario

    @property
    def note(self) -> str:
        lo, hi = self.used.degrees()
        slo, shi = self.scenario.degrees()
        plo, phi = self.physical.degrees() if self.physical else (math.nan, math.nan)
        return (
            f"roll band narrowed to [{lo:.1f}, {hi:.1f}] deg from the scenario's [{slo:.1f}, {shi:.1f}]: "
            f"the plant allows [{plo:.1f}, {phi:.1f}] deg (training wheel), less the stop clearance"
        )


def build_controller(
    spec: ScenarioSpec,
    plant_name: str,
    plant: Plant,
    cfg: ControllerConfig,
    residual: ResidualModel | None,
) -> tuple[SkiStuntController, BandChoice]:
    """The controller for ``spec`` on ``plant`` (reset already): the servo model is the
    steering lag the plant reports unless the scenario sets ``servo_time_constant``, the
    barriers grow obstacles by the body's reach it reports, the roll band is the scenario's
    intersected with what the plant allows (``control.turns.usable_roll_band``), the ramp is
    the scenario's, and the sharp-turn lift model is the plant's characterisation where there
    is one."""
    lag = getattr(plant, "steering_time_constant", None)
    if lag is not None and "servo_time_constant" not in spec.controller:
        cfg = cfg.with_fields("steering", servo_time_constant=float(lag()))
    footprint = getattr(plant, "footprint_radius", None)
    if footprint is not None:
        b = cfg.barriers
        cfg = cfg.with_fields("barriers", footprint_radius=max(b.footprint_radius, float(footprint())))
    limits = getattr(plant, "roll_limits", None)
    physical = limits() if limits is not None else None
    scenario_band = RollBand(cfg.safety.roll_min, cfg.safety.roll_max)
    try:
        used = usable_roll_band(cfg.safety, physical)
    except ValueError as exc:
        raise ScenarioError(f"{spec.name}: {exc}") from None
    from scenarios.characterise import load_lift_model

    ctl = SkiStuntController(
        nominal_params(plant_name), cfg, obstacles(spec), residual, band=used, ramp=ramp(spec),
        lift=load_lift_model(plant_name),
    )  # fmt: skip
    return ctl, BandChoice(scenario_band, physical, used)


def _row(
    state: TruckState,
    observed: TruckState,
    cmd: Command,
    diag: Diagnostics,
    flags: Any,
    ref_xy: np.ndarray,
) -> dict[str, float]:
    """One telemetry row. The state columns are the plant's TRUE state (what safety and
    success are judged on); ``*_observed`` is what the controller saw (sensor noise, delay,
    calibration error), the frame of ``roll_target``."""
    h_obs = diag.h_obs
    row: dict[str, float] = {
        "t": state.t,
        "x": state.x,
        "y": state.y,
        "yaw": state.yaw,
        "roll": state.roll,
        "roll_rate": state.roll_rate,
        "speed": state.speed,
        "steer": state.steer,
        "yaw_rate": state.yaw_rate,
        "roll_observed": observed.roll,
        "roll_rate_observed": observed.roll_rate,
        "cmd_speed": cmd.speed,
        "cmd_steer": cmd.steer,
        "roll_target": diag.roll_target,
        "roll_target_rate": diag.roll_target_rate,
        "roll_mu_law": diag.roll_mu_law,
        "roll_gain_change": diag.roll_gain_change,
        "online_roll": diag.online_roll,
        "online_samples": diag.online_samples,
        "u_yaw_nominal": diag.u_nom[1],
        "u_yaw_plan": diag.u_plan[1],
        "u_yaw_roll_law": diag.u_yaw_roll_law,
        "u_yaw_applied": diag.u_yaw_applied,
        "h_obs_min": min(h_obs) if h_obs else math.inf,
        "h_roll": diag.h_roll,
        "h_roll_rate": diag.h_roll_rate,
        "psi_obs_min": diag.psi_obs_min,
        "slack_sum": diag.slack,
        "slack_max": diag.slack_max,
        "solve_ms": diag.solve_ms,
        "cycle_ms": diag.cycle_ms,
        "gp_mean_x": diag.gp_mean[0],
        "gp_mean_y": diag.gp_mean[1],
        "gp_mean_roll": diag.gp_mean[2],
        "gp_sigma_x": diag.gp_sigma[0],
        "gp_sigma_y": diag.gp_sigma[1],
        "gp_sigma_roll": diag.gp_sigma[2],
        "margin_m": diag.margin_m,
        "solver_iterations": diag.solver_iterations,
        "two_wheel": flags.two_wheel,
        "training_wheel": flags.training_wheel,
        "collided": flags.collided,
        "rolled_over": flags.rolled_over,
        "filter_active": diag.filter_active,
        "filter_infeasible": diag.filter_infeasible,
        "tie_break": diag.tie_break,
        "steer_saturated": diag.steer_saturated,
        "phase_balance": diag.phase == "balance",
        "phase_initiate": diag.phase == "initiate",
        "replanned": diag.replanned,
        "plan_ms": diag.plan_ms,
        "solver_ok": diag.solver_status in ("solved", "almost_solved"),
        "ref_x": float(ref_xy[0]),
        "ref_y": float(ref_xy[1]),
    }
    for i, h in enumerate(h_obs):
        row[f"h_obs_{i}"] = h
    return row


def _columns(rows: list[dict[str, float]]) -> dict[str, np.ndarray]:
    if not rows:
        return {}
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        vals = [r[key] for r in rows]
        out[key] = np.asarray(vals, dtype=bool if isinstance(vals[0], bool) else float)
    return out


def run_scenario(
    spec: ScenarioSpec,
    options: RunOptions,
    wrap_plant: Callable[[Plant], Plant] | None = None,
) -> RunRecord:
    """Run one scenario; always writes summary.json, trajectory and events into out_dir.

    ``wrap_plant``: applied to the plant before the run (e.g. ``scenarios.onpolicy``'s
    sampling wrapper, which takes residual data along the closed loop).

    With one BLAS thread throughout, as in the sweep's workers: the GP's factors and products
    are then summed in the same order, so a run and the same seed inside a sweep are the
    same run (with more threads the round-off differs and the closed loop drifts apart after
    ~0.5 s); the 20 ms loop's small products gain nothing from threads anyway."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _run_scenario(spec, options, wrap_plant)


def _run_scenario(
    spec: ScenarioSpec,
    options: RunOptions,
    wrap_plant: Callable[[Plant], Plant] | None,
) -> RunRecord:
    out_dir = Path(options.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    use_gp = options.use_gp
    cfg = controller_config(spec, use_cbf=options.use_cbf, use_gp=use_gp)
    plant = make_plant(spec, options.plant)
    if wrap_plant is not None:
        plant = wrap_plant(plant)
    residual = load_residual(options.plant, options)
    state = plant.reset(start_pose(spec), seed=options.seed)
    # The barriers act on the point C2; a plant with a body (the twin) reports how far it
    # reaches beyond C2, and the controller grows every obstacle by that much.
    ctl, band = build_controller(spec, options.plant, plant, cfg, residual)
    if band.narrowed and options.progress:
        print(band.note, file=sys.stderr)
    ref = controller_reference(spec)
    recorder = recording.open_recorder(options.rerun, out_dir, spec, plant, state.t)  # or None
    ctl.reset(state, ref)
    cfg = ctl.cfg
    rows: list[dict[str, float]] = []
    events: list[dict[str, Any]] = []
    interrupted, error = False, None
    goal_tol = spec.goal.tolerance_m if spec.goal is not None else None
    n_steps = round(spec.duration_s / cfg.dt)
    wall0 = time.perf_counter()
    next_report = 1.0
    try:
        for _ in range(n_steps):
            cmd, diag = ctl.step(state, ref)
            plant.apply(cmd)
            state = plant.advance(cfg.dt)
            flags = plant.flags()
            for ev in plant.drain_events():
                events.append({"t": ev.t, "kind": ev.kind, "detail": ev.detail})
            if diag.slack > 1e-6 and (not rows or rows[-1]["slack_sum"] <= 1e-6):
                events.append({"t": state.t, "kind": "slack-used", "detail": f"{diag.slack:.3g}"})
            rows.append(_row(plant.true_state(), state, cmd, diag, flags, ref.point(state.t)))
            if recorder is not None:
                recorder.add_poses(state.t)
            if options.progress and state.t >= next_report:
                next_report += 1.0
                print(
                    f"\r  t = {state.t:5.1f} / {spec.duration_s:g} s",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
            if flags.rolled_over:
                break
            if diag.initiation_timed_out:
                events.append({"t": state.t, "kind": "initiation-timeout", "detail": ""})
                break
            if (
                goal_tol is not None
                and math.hypot(state.x - spec.goal.x, state.y - spec.goal.y) <= goal_tol
                and (spec.initiation.kind == "none" or flags.two_wheel)  # a stunt's on two wheels
            ):
                break
    except KeyboardInterrupt:
        interrupted, error = True, "interrupted by the user (Ctrl-C)"
    except PlantDivergedError as exc:
        interrupted, error = True, f"simulation diverged: {exc}"
    finally:
        if options.progress:
            print("", file=sys.stderr)
        trajectory = _columns(rows)
        summary = metrics.summarize(
            spec,
            trajectory,
            events,
            plant=options.plant,
            seed=options.seed,
            cbf=options.use_cbf,
            gp=residual is not None,
            wall_s=time.perf_counter() - wall0,
            interrupted=interrupted,
            error=error,
        )
        summary["gp_model"] = residual.name if residual is not None else "none"
        summary["cbf_gains"] = ctl.obs_gains.source
        summary["margin"] = cfg.barriers.margin
        summary["kp"], summary["kd"] = cfg.balance.kp, cfg.balance.kd
        summary["preset"] = spec.controller.get(PRESET_KEY, "project")
        summary["integral"] = cfg.balance.integral
        summary["online_gp"] = ctl.online is not None  # the truck's own roll residual learnt
        summary["footprint_radius_m"] = cfg.barriers.footprint_radius
        summary["guidance"] = cfg.guidance.guidance
        summary["roll_band_deg"] = list(band.used.degrees())
        summary["roll_band_narrowed"] = band.narrowed
        summary["plant_roll_limits_deg"] = list(band.physical.degrees()) if band.physical else None
        # which truck this run drove: the twin's randomisation draw (None for other plants)
        drawn = getattr(plant, "random_sample", None)
        summary["plant_randomization"] = drawn.as_record() if drawn is not None else None
        # before summary.json (written last, it marks a complete record); never raises
        summary.update(recording.finish(recorder, trajectory, events, summary))
        results.write_run(out_dir, summary, trajectory, events, spec)
        if options.plots and rows:
            plots.plot_run(out_dir, spec, trajectory)
    if interrupted and error and error.startswith("interrupted"):
        raise KeyboardInterrupt
    return RunRecord(
        summary=summary,
        out_dir=out_dir,
        success=bool(summary.get("success")),
        trajectory=trajectory,
    )
