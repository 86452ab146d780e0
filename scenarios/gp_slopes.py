"""How strongly the GP's steer dependence feeds back through the roll law.

    python -m scenarios.gp_slopes [--gp FILE] [--plant twin|analytic] [--steer-offset DEG] [--json]

The roll law (eq 21) cancels the GP's roll mean mu at the *observed* state, steer included.
A yaw rate u_k asks the steer delta(u_k) (eq 3 inverted, slope kappa = d delta / d u
[rad per rad/s]); a first-order servo moves the steer by beta (delta(u_k) - delta_k) within a
period, beta = 1 - exp(-dt / tau); the law then answers the change of mu it sees with

    delta u_{k+1} = -L delta u_k,   L = s beta kappa / g_roll,

s = d mu / d steer [rad/s^2 per rad] (the GP's slope at a fixed roll), g_roll = m v l_G cos(roll)
/ J_t. With |L| >= 1 the GP term alone makes the applied yaw rate alternate and grow, until the
roll dynamics, the servo or the bounds stop it: a limit cycle. The table gives s, kappa,
g_roll and L at balanced turns (the steer the nominal BEM holds at that roll and speed, where
the GP's data are; ``--steer-offset`` moves the steer off it, as in a transient), together
with the slopes in roll rate and steer rate.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from control.config import ControllerConfig
from control.nominal import roll_gain, steer_from_yaw_rate
from control.params import TruckParams
from control.residual import ResidualModel, ResidualQuery

SPEEDS = (1.5, 2.0, 2.5, 3.0, 3.5)  # [m/s] the two-wheel speeds the scenarios drive
ROLLS_DEG = (-8.0, -3.0, 0.0, 3.0)  # the twin's band is about [-12, +3.5] deg
STEER_STEP = 0.005  # [rad] central-difference step, a twelfth of the twin GP's roll-output steer length scale (~0.06 rad): the difference's error goes as (step / scale)^2
RATE_STEP = 0.1  # [rad/s] for the roll-rate and steer-rate slopes


@dataclass(frozen=True)
class SteerLoop:
    """One balanced turn: speed [m/s], roll [deg], its steer [deg], the GP roll mean [rad/s^2]
    and its slopes in steer [per rad], roll rate and steer rate [per rad/s], the law's
    kappa [rad per rad/s] and g_roll [rad/s^2 per rad/s], and the loop gain L."""

    speed: float
    roll_deg: float
    steer_deg: float
    mu: float
    d_mu_d_steer: float
    d_mu_d_roll_rate: float
    d_mu_d_steer_rate: float
    kappa: float
    g_roll: float
    loop_gain: float


def steer_loop(
    residual: ResidualModel, p: TruckParams, cfg: ControllerConfig, speed: float, roll: float, steer_offset: float = 0.0
) -> SteerLoop:
    """The module docstring's quantities at the balanced turn of ``roll`` [rad] at ``speed``,
    the steer moved by ``steer_offset`` [rad] off it (a transient, off the GP's data)."""
    u = -p.gravity * math.tan(roll) / speed  # nominal BEM: the yaw rate balanced at this roll
    steer = steer_from_yaw_rate(p, speed, u, roll) + steer_offset
    kappa = (steer_from_yaw_rate(p, speed, u + 1e-3, roll) - steer_from_yaw_rate(p, speed, u - 1e-3, roll)) / 2e-3
    rows = [  # (steer, roll_rate, steer_rate)
        (steer, 0.0, 0.0),
        (steer + STEER_STEP, 0.0, 0.0), (steer - STEER_STEP, 0.0, 0.0),
        (steer, RATE_STEP, 0.0), (steer, -RATE_STEP, 0.0),
        (steer, 0.0, RATE_STEP), (steer, 0.0, -RATE_STEP),
    ]  # fmt: skip
    n, a = len(rows), np.asarray(rows)
    q = ResidualQuery(
        x_dot=np.full(n, speed), y_dot=np.zeros(n), roll=np.full(n, roll), roll_rate=a[:, 1],
        steer=a[:, 0], speed=np.full(n, speed), steer_rate=a[:, 2],
    )  # fmt: skip
    mu = [float(m) for m in residual.predict(q, variance=False, roll_gradient=False).mean[:, 2]]
    s = (mu[1] - mu[2]) / (2 * STEER_STEP)
    tau = cfg.steering.servo_time_constant
    beta = 1.0 - math.exp(-cfg.dt / tau) if tau > 0 else 1.0
    g = roll_gain(p, roll, speed)
    return SteerLoop(
        speed=speed, roll_deg=math.degrees(roll), steer_deg=math.degrees(steer), mu=mu[0], d_mu_d_steer=s,
        d_mu_d_roll_rate=(mu[3] - mu[4]) / (2 * RATE_STEP), d_mu_d_steer_rate=(mu[5] - mu[6]) / (2 * RATE_STEP),
        kappa=kappa, g_roll=g, loop_gain=s * beta * kappa / g,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenarios.gp_slopes", description=__doc__.split("\n")[0])
    ap.add_argument("--gp", type=Path, default=None, help="GP model file (default: the plant's shipped GP)")
    ap.add_argument("--plant", choices=("twin", "analytic"), default="twin")
    ap.add_argument("--steer-offset", type=float, default=0.0, metavar="DEG",
                    help="evaluate this far off the balanced steer [deg] (a transient)")
    ap.add_argument("--json", action="store_true", help="machine-readable output")
    args = ap.parse_args(argv)
    from scenarios.gp_adapter import residual_for_plant

    if args.gp is not None and not args.gp.is_file():
        print(f"gp_slopes: error: no GP model file {args.gp}", file=sys.stderr)
        return 2
    try:
        residual = residual_for_plant(args.plant, args.gp)
    except (OSError, ValueError, KeyError) as e:
        print(f"gp_slopes: error: cannot load the GP: {e}", file=sys.stderr)
        return 2
    p, cfg = TruckParams(), ControllerConfig()
    if not math.isfinite(args.steer_offset) or abs(args.steer_offset) > 30.0:
        print(f"gp_slopes: error: --steer-offset must be within +-30 deg, got {args.steer_offset}", file=sys.stderr)
        return 2
    off = math.radians(args.steer_offset)
    rows = [steer_loop(residual, p, cfg, v, math.radians(r), off) for v in SPEEDS for r in ROLLS_DEG]
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=1))
        return 0
    print("  v   roll  steer     mu  dmu/dsteer  dmu/droll_rate  dmu/dsteer_rate  kappa  g_roll  loop gain L")
    for r in rows:
        print(f"{r.speed:4.1f} {r.roll_deg:+5.1f} {r.steer_deg:+6.2f} {r.mu:+6.2f} {r.d_mu_d_steer:+11.1f} "
              f"{r.d_mu_d_roll_rate:+15.2f} {r.d_mu_d_steer_rate:+16.2f} {r.kappa:6.3f} {r.g_roll:7.2f} {r.loop_gain:+12.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
