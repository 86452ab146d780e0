"""Guidance learns how this truck turns, and the safe planner brakes below the two-wheel
speeds only for the barriers: the lean-offset estimate converges to a truck's balance
offset and narrows only the side it weakens; braking the certificate does not need stops
at the floor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.config import ControllerConfig
from control.guidance import Guidance, GuidanceState
from control.params import TruckParams
from control.safe_planner import barriers_need_braking
from control.types import RollBand, TruckState

P = TruckParams.paper_nominal()
CFG = ControllerConfig()
TWIN_BAND = RollBand(math.radians(-12.0), math.radians(3.5))


def _steady_turn(t: float, speed: float, yaw_rate: float, offset: float) -> TruckState:
    """A truck in a steady turn holding ``offset`` [rad] more roll than the nominal BEM."""
    roll = math.atan(-speed * yaw_rate / P.gravity) + offset
    return TruckState(t, 0.0, 0.0, 0.0, roll, 0.0, speed, 0.0, yaw_rate, speed, 0.0)


def test_lean_offset_estimate_converges_and_narrows_the_weakened_side() -> None:
    g = Guidance(P, CFG, TWIN_BAND, ())
    gs = GuidanceState(phase="balance")
    offset = math.radians(0.6)
    for k in range(400):  # 8 s of a steady right turn at 1.5 m/s
        gs = g._estimate_lean_offset(gs, _steady_turn(k * CFG.dt, 1.5, -0.3, offset), 0.0)
    assert abs(gs.lean_offset - offset) < math.radians(0.05)
    nominal = g._turns_now(_steady_turn(0.0, 1.5, -0.3, 0.0), 0.0)
    learned = g._turns_now(_steady_turn(0.0, 1.5, -0.3, 0.0), gs.lean_offset)
    assert learned.a_right < nominal.a_right  # a truck that needs more roll turns right less
    assert learned.a_left == nominal.a_left  # and is never credited with a stronger left turn
    # a truck in transient roll teaches nothing
    moving = TruckState(0.0, 0.0, 0.0, 0.0, 0.05, 0.5, 1.5, 0.0, -0.3, 1.5, 0.0)
    assert g._estimate_lean_offset(GuidanceState(phase="balance"), moving, 0.0).lean_offset == 0.0


@pytest.mark.parametrize("offset_deg", [2.0, -2.0])
def test_a_lean_offset_past_a_narrow_side_leaves_both_turns(offset_deg: float) -> None:
    """A band whose weak side is narrower than the estimate's bound (a truck whose training
    wheel leaves +1.5 deg): the estimate narrows that side to a tenth of its lean, never through
    zero lean, so the planner can still turn both ways."""
    band = RollBand(math.radians(-1.5 if offset_deg < 0 else -12.0), math.radians(1.5 if offset_deg > 0 else 3.5))
    g = Guidance(P, CFG, band, ())
    nominal = g._turns_now(_steady_turn(0.0, 1.5, 0.0, 0.0), 0.0)
    turns = g._turns_now(_steady_turn(0.0, 1.5, 0.0, 0.0), math.radians(offset_deg))
    weak, strong = (turns.a_right, turns.a_left) if offset_deg > 0 else (turns.a_left, turns.a_right)
    weak_nom, strong_nom = (nominal.a_right, nominal.a_left) if offset_deg > 0 else (nominal.a_left, nominal.a_right)
    assert 0.0 < weak < weak_nom and strong == strong_nom
    pb = g._planning_band(math.radians(offset_deg))
    assert pb.lo < 0.0 < pb.hi


def test_braking_past_the_speed_band_is_needed_only_where_a_barrier_row_binds() -> None:
    h = 3
    plan = np.array([[-1.0, 0.1]] * h)  # braking 1 m/s^2 below the nominal u_v = 0
    u_nom = np.zeros((h, 2))
    slacks = np.zeros(h)
    # one obstacle: psi_k + d psi_k / d u_v,0 * u_v,0 >= 0, written G z <= h
    G = np.zeros((h, 2 * h + h))
    G[:, 0] = 1.0  # more u_v (less braking) lowers psi
    G[:, 2 * h :] = -np.eye(h)
    loose = np.full(h, 5.0)  # the unbraked plan keeps psi >= 0: braking is the cost's choice
    tight = np.full(h, -0.5)  # only a braked plan keeps psi >= 0
    assert not barriers_need_braking(G, loose, plan, slacks, u_nom, 0.2, h)
    assert barriers_need_braking(G, tight, plan, slacks, u_nom, 0.2, h)
    assert not barriers_need_braking(G[:0], loose[:0], plan, slacks[:0], u_nom, 0.2, 0)


def test_the_ramp_is_a_keep_out_disc_for_the_plans() -> None:
    """Past the lift the truck must not drive back over its ramp: guidance plans around a
    disc that holds the ramp's whole footprint, grown by the body's reach; without a ramp
    there is no extra disc."""
    from control.types import Ramp

    reach = 0.3
    cfg = CFG.with_fields("barriers", footprint_radius=reach)
    ramp = Ramp(x=2.0, y=-1.0, yaw=0.7, length=0.8, width=0.3, height=0.1, lateral_offset=0.5)
    g = Guidance(P, cfg, TWIN_BAND, (), ramp)
    assert len(Guidance(P, cfg, TWIN_BAND, ()).discs) == 0 and len(g.discs) == 1
    d = g.discs[0]
    c, s = math.cos(ramp.yaw), math.sin(ramp.yaw)
    foot_x, foot_y = ramp.x - s * ramp.lateral_offset, ramp.y + c * ramp.lateral_offset
    for along in (0.0, ramp.length):
        for across in (-ramp.width / 2, ramp.width / 2):
            cx, cy = foot_x + c * along - s * across, foot_y + s * along + c * across
            assert math.hypot(cx - d.x, cy - d.y) <= d.r - reach + 1e-9
    # a barrier holds the truck off it as off an obstacle, so it is planned round like one
    from control.types import Obstacle

    k = ramp.keep_out()
    like = Guidance(P, cfg, TWIN_BAND, (Obstacle(k.x, k.y, k.radius + reach),)).discs[0]
    for v in (1.0, 3.0):
        assert float(d.radius(v)) == pytest.approx(float(like.radius(v)))


def test_the_ramp_barrier_arms_on_two_wheels_once_the_truck_is_clear_of_it() -> None:
    """The ramp's keep-out disc joins the barriers only when its barrier can hold: on two
    wheels with C2 outside the disc; once armed it stays armed, and a planner without a ramp
    never arms one."""
    from control.safe_planner import SafePlanner
    from control.types import Obstacle

    keep_out = Obstacle(2.0, 0.0, 0.5, buffer=0.3)
    sp = SafePlanner(P, CFG, (), keep_out)
    st = sp.reset()

    def at(x: float) -> TruckState:
        return TruckState(0.0, x, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0)

    assert not sp._ramp_clear(st, at(2.5), "balance", 0.0)  # on it
    assert not sp._ramp_clear(st, at(3.0), "initiate", 0.0)  # clear, not yet on two wheels
    assert sp._ramp_clear(st, at(3.0), "balance", 0.0)
    assert not sp._ramp_clear(st, at(3.0), "balance", 0.5)  # the sigma margin grows the disc
    armed = st.__class__(plan=st.plan, ramp_armed=True)
    assert sp._ramp_clear(armed, at(2.5), "balance", 0.0)
    assert not SafePlanner(P, CFG, ())._ramp_clear(armed, at(9.0), "balance", 0.0)
    assert not SafePlanner(P, CFG.with_fields("barriers", use_cbf=False), (), keep_out)._ramp_clear(
        st, at(9.0), "balance", 0.0
    )


class _WorldDrift:
    """A residual with no roll term and a planar drift fixed in the world's frame, the
    acceleration w [m/s^2] (a slope or a wind): its part normal to the velocity turns with
    the heading, as the paper plant's f_u does."""

    name = "world-drift"

    def __init__(self, w: tuple[float, float]) -> None:
        self.w = np.array(w)

    def predict(self, query, *, variance=True, roll_gradient=True):  # type: ignore[no-untyped-def]
        from control.residual import ResidualPrediction

        n = len(query)
        mean = np.zeros((n, 3))
        mean[:, :2] = self.w
        return ResidualPrediction(mean, np.zeros((n, 3)), np.zeros((n, 3)))


def test_the_turn_set_allows_for_a_heading_dependent_drift_over_the_turn_not_its_start() -> None:
    """A drift w fixed in the world: normal to the velocity at heading psi it is
    a_n(psi) = -w_x sin(psi) + w_y cos(psi). A left turn from psi passes psi .. psi + a quarter
    turn, a right one psi .. psi - a quarter turn; each side loses the drift's mean over its
    turn where that pushes out of it, and gains nothing where it pushes in."""
    from control.guidance import DRIFT_HEADINGS, DRIFT_TURN

    band = RollBand(math.radians(-10.0), math.radians(10.0))
    w = (0.0, -0.4)  # pushes towards -y
    g = Guidance(P, CFG, band, (), residual=_WorldDrift(w))
    nominal = Guidance(P, CFG, band, ())._turns_now(_steady_turn(0.0, 2.0, 0.0, 0.0))
    psi = np.linspace(0.0, DRIFT_TURN, DRIFT_HEADINGS)  # the headings the set samples

    def mean_normal(headings: np.ndarray) -> float:
        return float(np.mean(-w[0] * np.sin(headings) + w[1] * np.cos(headings)))

    heading_x = _steady_turn(0.0, 2.0, 0.0, 0.0)  # yaw 0: the drift is to the truck's right
    t = g._turns_now(heading_x)
    # a left turn from yaw 0 turns the drift from fully against it to along-track
    assert t.a_left == pytest.approx(nominal.a_left + mean_normal(psi), abs=1e-9)
    assert mean_normal(psi) < -0.2
    # a right turn from yaw 0: the drift pushes into it all the way, no credit
    assert t.a_right == pytest.approx(nominal.a_right)
    # heading +90 deg: the drift starts along-track and turns into a push into either turn
    north = TruckState(0.0, 0.0, 0.0, math.pi / 2, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0)
    t90 = g._turns_now(north)
    assert (t90.a_left, t90.a_right) == pytest.approx((nominal.a_left, nominal.a_right))
    # heading 180 deg, the mirror of yaw 0: now the right turn is the one it pushes out of
    west = TruckState(0.0, 0.0, 0.0, math.pi, 0.0, 0.0, 2.0, 0.0, 0.0, -2.0, 0.0)
    t180 = g._turns_now(west)
    assert t180.a_left == pytest.approx(nominal.a_left)
    assert t180.a_right == pytest.approx(nominal.a_right - mean_normal(math.pi - psi), abs=1e-9)
    assert t180.a_right == pytest.approx(t.a_left, abs=1e-9)


def test_a_truck_further_off_its_plan_than_the_goals_tolerance_replans() -> None:
    """Between re-planning times, a plan is made again at once when the truck is
    ``replan_offset`` off it, or, on the way to a goal, further off than the goal's tolerance:
    a plan made from where the truck is has no offset left to close."""
    from control.paths import PlannedPath
    from control.types import Reference

    g = Guidance(P, CFG, RollBand(math.radians(-10.0), math.radians(10.0)), ())
    xs = np.linspace(0.0, 20.0, 101)
    plan = PlannedPath.from_arrays(0.0, 20.0 / 3.0 / 100, xs, 0 * xs, 0 * xs, 0 * xs, np.full(101, 3.0),
                                   reached=True, cost=20.0 / 3.0)  # fmt: skip
    gs = GuidanceState(phase="balance", path=plan, replan_at=math.inf)
    obs = TruckState(1.0, 5.0, 0.6, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 3.0, 0.0)  # 0.6 m off the plan
    assert 0.6 < CFG.planner.replan_offset
    tight = Reference("goal", 3.0, goal=(20.0, 0.0), tolerance=0.5)
    loose = Reference("goal", 3.0, goal=(20.0, 0.0), tolerance=1.0)
    new, replanned, _ = g._maybe_replan(gs, obs, tight)
    assert replanned and new.path is not plan and math.hypot(new.path.x[0] - 5.0, new.path.y[0] - 0.6) < 1e-6
    same, replanned, _ = g._maybe_replan(gs, obs, loose)
    assert not replanned and same.path is plan


def test_a_barrier_brakes_a_truck_it_holds_far_below_the_guidance_speed() -> None:
    """A truck crawling at 0.5 m/s, 0.5 m short of an obstacle's keep-out ring, while guidance
    asks 2.6 m/s: the speed loop's u_v,nom = k (2.6 - 0.5) is past every braking band, so room
    measured from it alone leaves the barrier nothing (the truck would creep on into the
    obstacle); the barrier brakes it anyway (its speed command falls below the speed it is
    going), and with no obstacle it speeds up."""
    from dataclasses import replace

    from control.guidance import GuidanceOutput
    from control.safe_planner import SafePlanner
    from control.types import Obstacle

    h = CFG.mpc.horizon
    v, v_guid, k = 0.5, 2.6, CFG.guidance.speed_gain
    obs = TruckState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, v, 0.0, 0.0, v, 0.0)
    band = RollBand(math.radians(-10.0), math.radians(3.5))
    u_nom = np.column_stack([np.full(h, k * (v_guid - v)), np.zeros(h)])
    chi_d = np.array([[v * CFG.dt * (i + 1), 0.0, 0.0, v, 0.0, 0.0] for i in range(h)])
    g = GuidanceOutput("balance", v_guid, u_nom, chi_d, band)
    ahead = Obstacle(1.5, 0.0, 0.75, buffer=0.25)  # the keep-out ring: 1 m round (1.5, 0)

    def command(obstacles: tuple[Obstacle, ...]) -> float:
        sp = SafePlanner(P, CFG, obstacles)
        st = replace(sp.reset(), speed_cmd=v)  # last cycle's command: the speed it holds
        out, _ = sp.step(st, obs, g, np.zeros((h, 3)), 0.0, 0.0, 0.0)
        return out.speed_cmd

    assert command((ahead,)) < v
    assert command(()) > v
