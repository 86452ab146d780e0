"""On-policy residual data: samples taken along closed-loop runs of scenarios.

Excitation data (``scenarios.excitation``) come from a roll law with dither and yaw kicks:
steer rates of several rad/s, roll references jumping between levels. The controller's own
closed loop lives elsewhere (steer rates of a few deg/s, long steady turns at the edge of
the roll band, initiations and handovers), and a GP fitted only on excitation data
extrapolates there (DESIGN 2 item 5, ``docs/STATUS.md``). Sampling the states the
controller actually visits, and refitting on them together with excitation data, is the
standard cure (data aggregation, as in DAgger: run the current controller, add its states).

``SamplingPlant`` wraps any ``twin.interface.Plant``. Every ``advance(dt)`` of the runner
is stepped through physics step by physics step, so one sample per control period is taken
exactly as the excitation takes them: from the true states s(t - h), s(t), s(t + h) with
2h = dt (the whole control period), central differences for the accelerations, the steer
rate and dv/dt (``scenarios.excitation.sample_row``). The period is advanced in two
halves, which leaves the run unchanged (see ``SamplingPlant.advance``). Samples are kept
only on two wheels without a collision (at the three states), every ``stride``-th period;
those where the training wheel touched at one of the three states are kept but flagged.
(The excitation checks the training wheel at every physics step; stepping the run that
finely would change it.)

State columns (``StateSource``). ``"true"``: the state columns are the true state at the
window's centre. ``"observed"``: they are the observation the plant returned there (what the
controller queries the GP with: noise, delay and calibration errors included), and the
steer rate is the observed steer's change over the window; the accelerations stay the true
state's central differences in both. A residual is the true acceleration less the nominal
model at the state the controller holds, so only in the observed frame does a calibration
error show in the data: with a balance-angle error the observed roll is the true one less a
constant, the nominal model is evaluated at the wrong roll, and the GP learns the
difference (in the true frame that twin's data are a nominal truck's).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learning.dataset import STATE_SOURCES, StateSource
from learning.samples import RAW_COLUMNS, Samples
from scenarios.excitation import physics_timestep, sample_row
from scenarios.spec import ScenarioSpec
from twin.interface import Command, Plant, TruckState


def observed_sample_row(
    oa: TruckState, oc: TruckState, ob: TruckState, sa: TruckState, sc: TruckState, sb: TruckState,
    cmd: Command,
) -> list[float]:  # fmt: skip
    """One ``RAW_COLUMNS`` row in the observed frame (module docstring): the state columns
    of the observation ``oc`` at the window's centre, the steer rate from the observations
    ``oa``, ``ob`` at its ends, the accelerations from the true states ``sa``, ``sb``."""
    row = dict(zip(RAW_COLUMNS, sample_row(sa, sc, sb, cmd), strict=True))
    row.update({k: float(getattr(oc, k)) for k in TruckState.field_names()})
    row["steer_rate"] = (ob.steer - oa.steer) / (sb.t - sa.t)
    return [row[c] for c in RAW_COLUMNS]


class SamplingPlant:
    """A ``Plant`` that behaves as the wrapped one and keeps residual samples.

    ``rows`` (list of ``RAW_COLUMNS`` rows) and ``training_wheel`` (list of bool) grow by
    at most one sample per ``advance``; ``state`` picks the frame of their state columns
    (module docstring). All other attributes are the wrapped plant's.
    """

    def __init__(self, plant: Plant, stride: int = 1, state: StateSource = "true") -> None:
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if state not in STATE_SOURCES:
            raise ValueError(f"unknown state source {state!r}; known: {', '.join(STATE_SOURCES)}")
        self._plant = plant
        self.stride = stride
        self.state = state
        self._obs: TruckState | None = None  # the observation the last reset / advance returned
        self.rows: list[list[float]] = []
        self.training_wheel: list[bool] = []
        self._cmd = Command(speed=0.0, steer=0.0)
        self._period = 0
        self._dt_phys = physics_timestep(plant)

    def __getattr__(self, name: str) -> Any:  # everything not sampled is the plant's own
        return getattr(self._plant, name)

    def reset(self, start: Any, seed: int = 0) -> TruckState:
        self._period = 0
        self._obs = self._plant.reset(start, seed=seed)
        return self._obs

    def apply(self, command: Command) -> None:
        self._cmd = command
        self._plant.apply(command)

    def advance(self, dt: float) -> TruckState:
        plant = self._plant
        self._period += 1
        n = round(dt / self._dt_phys)
        oa = self._obs
        unpaired = self.state == "observed" and oa is None  # no observation before this window
        if n < 2 or n % 2 or abs(n * self._dt_phys - dt) > 1e-9 or self._period % self.stride or unpaired:
            self._obs = plant.advance(dt)
            return self._obs
        # Two half periods. With the twin's 2 ms step and 20 ms period each half is one of
        # its 5-step drive-refresh chunks, so the run is the one an unwrapped plant gives
        # (and its sensor noise is keyed by time, not by the number of advances).
        sa, f0 = plant.true_state(), plant.flags()
        oc = plant.advance(0.5 * dt)
        sc, f1 = plant.true_state(), plant.flags()
        obs = self._obs = plant.advance(0.5 * dt)
        sb, f2 = plant.true_state(), plant.flags()
        flags = (f0, f1, f2)
        if all(f.two_wheel and not f.collided and not f.rolled_over for f in flags):
            if self.state == "observed":
                assert oa is not None  # (unpaired windows are not sampled)
                row = observed_sample_row(oa, oc, obs, sa, sc, sb, self._cmd)
            else:
                row = sample_row(sa, sc, sb, self._cmd)
            if all(math.isfinite(v) for v in row):
                self.rows.append(row)
                self.training_wheel.append(any(f.training_wheel for f in flags))
        return obs

    def samples(self) -> Samples | None:
        """The samples so far (None if there are none)."""
        if not self.rows:
            return None
        return Samples(np.array(self.rows, dtype=np.float64), np.array(self.training_wheel))


@dataclass(frozen=True)
class PolicyRunLog:
    """What one closed-loop run gave (JSON-ready via ``dataclasses.asdict``)."""

    scenario: str
    speed_mps: float  # the run's cruise speed [m/s]
    seed: int
    samples: int
    training_wheel_samples: int
    success: bool
    outcome: str  # "success", or the failed criteria ("collided", "rolled_over", ...)
    roll_tracking_rms_deg: float | None = None  # summary.json's, None where it has none
    min_h_geometric: float | None = None  # [m^2] summary.json's, None without obstacles


def _finite_or_none(value: Any) -> float | None:
    """A summary figure for JSON: None where it is missing, NaN or infinite."""
    from scenarios.metrics import is_finite_number

    return float(value) if is_finite_number(value) else None


def _outcome(summary: dict[str, Any]) -> str:
    if summary.get("success"):
        return "success"
    bad = [
        k for k in ("collided", "rolled_over", "roll_max_exceeded", "interrupted") if summary.get(k)
    ]
    for k in ("reached_goal", "tracked_reference", "two_wheel_ok"):
        if summary.get(k) is False:
            bad.append(f"not {k}")
    return ", ".join(bad) or "failed"


def policy_specs(
    scenarios: Sequence[str], overrides: Sequence[str] = (), speeds: Sequence[float] = ()
) -> list[ScenarioSpec]:
    """The scenarios to drive: each of ``scenarios`` (built-in names or files) with the
    ``--set``-style ``overrides``, once per speed of ``speeds`` [m/s] (or at its own speed;
    ``scenarios.spec.speed_overrides``: a line reference is scaled with it). Bad input
    raises ``ScenarioError`` here, before any run."""
    from scenarios.spec import load_scenario, speed_overrides, with_overrides

    out: list[ScenarioSpec] = []
    for name in scenarios:
        base = load_scenario(name, overrides)
        out += [with_overrides(base, speed_overrides(base, v)) for v in speeds] or [base]
    return out


def collect_on_policy(
    specs: Sequence[ScenarioSpec],
    seeds: Sequence[int],
    *,
    plant: str = "twin",
    use_gp: bool = False,
    gp_path: Path | None = None,
    stride: int = 4,
    state: StateSource = "true",
    on_run: Callable[[PolicyRunLog], None] | None = None,
) -> tuple[Samples, list[PolicyRunLog]]:
    """Run every scenario of ``specs`` (:func:`policy_specs`) with every seed and return
    the pooled samples and one log per run. ``use_gp`` / ``gp_path``: the controller that
    drives (no GP by default: the first round of data aggregation); ``state``: the frame of
    the samples' state columns (``SamplingPlant``)."""
    from scenarios.runner import RunOptions, run_scenario

    parts: list[Samples] = []
    logs: list[PolicyRunLog] = []
    for spec in specs:
        for seed in seeds:
            wrapped: list[SamplingPlant] = []

            def wrap(p: Plant, into: list[SamplingPlant] = wrapped) -> Plant:
                into.append(SamplingPlant(p, stride=stride, state=state))
                return into[-1]  # type: ignore[return-value]

            with tempfile.TemporaryDirectory(prefix="skistunt-onpolicy-") as tmp:
                opts = RunOptions(
                    plant=plant, seed=int(seed), out_dir=Path(tmp), rerun="off",
                    use_gp=use_gp, gp_path=gp_path, plots=False,
                )  # fmt: skip
                rec = run_scenario(spec, opts, wrap_plant=wrap)
            s = wrapped[0].samples()
            if s is not None:
                parts.append(s)
            log = PolicyRunLog(
                scenario=spec.name,
                speed_mps=spec.vehicle.speed_mps,
                seed=int(seed),
                samples=0 if s is None else len(s),
                training_wheel_samples=0 if s is None else int(s.training_wheel.sum()),
                success=rec.success,
                outcome=_outcome(rec.summary),
                roll_tracking_rms_deg=_finite_or_none(rec.summary.get("roll_tracking_rms_deg")),
                min_h_geometric=_finite_or_none(rec.summary.get("min_h_geometric")),
            )
            logs.append(log)
            if on_run is not None:
                on_run(log)
    if not parts:
        raise RuntimeError("no samples on two wheels in any run")
    return Samples.concatenate(parts), logs
