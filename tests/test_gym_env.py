"""The Gymnasium environment (issue 14 item 5) and its safety-filter wrapper."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings
from importlib.metadata import entry_points

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from control.barriers import roll_barrier  # noqa: E402
from control.params import TruckParams  # noqa: E402
from scenarios.gym_env import (  # noqa: E402
    EnvConfig,
    RewardConfig,
    SkiStuntEnv,
    observation_names,
)
from scenarios.gym_register import ENV_ID  # noqa: E402
from scenarios.gym_safety import (  # noqa: E402
    SafetyFilterConfig,
    SafetyFilterWrapper,
    SafetyLimits,
    filter_action,
)
from twin.interface import TruckState  # noqa: E402

HARD_LEFT = np.array([2.5, math.radians(30.0)], dtype=np.float32)  # leans the truck over


def _episode(env: gym.Env, seed: int, actions: np.ndarray) -> list[tuple]:
    """(obs, reward, terminated, truncated, true state) per step until the end."""
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info["true_state"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info["true_state"]))
        if term or trunc:
            break
    return out


def _random_actions(env: gym.Env, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = env.action_space.low, env.action_space.high
    return (lo + (hi - lo) * rng.random((n, 2))).astype(np.float32)


# ---------------------------------------------------------------------- the environment
@pytest.mark.parametrize(("scenario", "plant"), [("twin-obstacle", "twin"), ("paper-a", "analytic"),
                                                 ("twin-slalom", "twin")])  # fmt: skip
def test_check_env_passes(scenario: str, plant: str) -> None:
    env = SkiStuntEnv(scenario, plant)
    with warnings.catch_warnings():
        # physical units on purpose: set-points in m/s and rad, positions unbounded; frames
        # are checked in their own process (MuJoCo takes its GL backend at import)
        warnings.filterwarnings(
            "ignore", message=".*(symmetric and normalized|infinity|alternative render modes).*"
        )
        check_env(env)
    assert env.observation_space.shape == (len(observation_names(2)),)
    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float32


def test_entry_point_is_declared_and_the_id_makes_the_environment() -> None:
    """gymnasium < 1.0 registers the id from the entry point on ``import gymnasium``;
    >= 1.0 (no plugin loader) through gymnasium's ``module:id`` form. A fresh process each."""
    (ep,) = [e for e in entry_points(group="gymnasium.envs") if e.name == "skistunt"]
    assert ep.value == "scenarios.gym_register:register_envs"
    plugins = hasattr(gym.envs.registration, "load_plugin_envs")
    env_id = ENV_ID if plugins else f"scenarios.gym_env:{ENV_ID}"
    code = (
        "import json, sys, gymnasium as gym; "
        f"env = gym.make({env_id!r}, scenario='twin-slalom', plant='analytic'); "
        "obs, _ = env.reset(seed=1); "
        "print(json.dumps([env.spec.id, env.unwrapped.scenario.name, len(obs)]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.strip().splitlines()[-1]  # fmt: skip
    assert json.loads(out) == [ENV_ID, "twin-slalom", len(observation_names(2))]
    assert gym.make(ENV_ID).unwrapped.plant_name == "twin"  # registered here by the import


def test_a_thousand_random_actions_on_the_twin_never_raise() -> None:
    env = SkiStuntEnv()  # twin-obstacle, randomised twins
    env.reset(seed=0)
    ends = 0
    for a in _random_actions(env, 1000, seed=0):
        obs, r, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs) and math.isfinite(r)
        assert "diverged" not in info
        if term or trunc:
            ends += 1
            env.reset()
    assert ends >= 1  # random driving ends episodes (collision, rollover)


def test_same_seed_same_episode_bit_for_bit() -> None:
    a, b = SkiStuntEnv(), SkiStuntEnv()
    actions = _random_actions(a, 120, seed=3)
    first = _episode(a, 11, actions)
    _episode(a, 12, actions)  # another twin in between: a reset restores everything
    again, other = _episode(a, 11, actions), _episode(b, 11, actions)
    for ep in (again, other):
        assert len(ep) == len(first)
        for x, y in zip(first, ep, strict=True):
            np.testing.assert_array_equal(x[0], y[0])
            np.testing.assert_array_equal(x[4], y[4])
            assert x[1:4] == y[1:4]


def test_each_reset_draws_a_new_randomised_twin() -> None:
    env = SkiStuntEnv()
    samples = set()
    for seed in (None, None, 5):
        env.reset(seed=seed)
        samples.add(env.plant.random_sample)
    assert len(samples) == 3
    env.reset(seed=5)
    assert env.plant.random_sample in samples


def test_progress_reward_sums_to_the_distance_gained() -> None:
    """With only the progress weight, the return telescopes: d_0 - d_end to the goal, and
    u . (p_end - p_0) along a line."""
    only = EnvConfig(reward=RewardConfig(lateral=0.0, two_wheel=0.0, goal_bonus=0.0,
                                         crash_penalty=0.0))  # fmt: skip
    for scenario in ("twin-obstacle", "twin-slalom"):
        env = SkiStuntEnv(scenario, config=only)
        ep = _episode(env, 2, np.tile(np.array([2.0, 0.05], np.float32), (150, 1)))
        p0, p1 = ep[0][4][1:3], ep[-1][4][1:3]
        sc = env.scenario
        if sc.goal is not None:
            g = np.array([sc.goal.x, sc.goal.y])
            gained = np.linalg.norm(g - p0) - np.linalg.norm(g - p1)
        else:
            u = np.array([sc.reference.vx, sc.reference.vy])
            gained = u @ (p1 - p0) / np.linalg.norm(u)
        assert sum(step[1] for step in ep) == pytest.approx(gained, abs=1e-9)
        assert gained > 0.5


def test_termination_on_rollover_and_truncation_at_the_duration() -> None:
    env = SkiStuntEnv()
    ep = _episode(env, 0, np.tile(HARD_LEFT, (500, 1)))
    assert ep[-1][2] and not ep[-1][3] and len(ep) < 200  # terminated, well before 20 s
    assert ep[-1][1] < -5  # the crash penalty
    short = SkiStuntEnv("paper-a", "analytic", overrides=["duration_s=0.2"])
    ep = _episode(short, 0, np.tile(np.array([2.5, 0.0], np.float32), (50, 1)))
    assert len(ep) == 1 + 10 and ep[-1][3] and not ep[-1][2]  # 0.2 s of 20 ms steps


def test_observation_is_relative_to_the_goal_and_obstacles() -> None:
    env = SkiStuntEnv("twin-obstacle", "analytic")  # noise-free: the true start
    obs, _ = env.reset(seed=0)
    o = dict(zip(observation_names(2), obs.tolist(), strict=True))
    assert o["target_dx"] == pytest.approx(18.0) and o["target_dy"] == pytest.approx(0.0)
    assert o["target_distance"] == pytest.approx(18.0) and o["time_left"] == pytest.approx(20.0)
    assert o["obstacle0_dx"] == pytest.approx(8.0) and o["obstacle0_dy"] == pytest.approx(-0.4)
    assert o["obstacle0_clearance"] == pytest.approx(math.hypot(8.0, 0.4) - 2.0, abs=1e-6)
    assert o["obstacle1_clearance"] == 100.0  # padding: one obstacle only


def test_rgb_array_frames_from_mujocos_renderer() -> None:
    code = (
        "import json, numpy as np; from scenarios.gym_env import SkiStuntEnv, EnvConfig; "
        "from scenarios.gym_render import RenderUnavailable\n"
        "out = []\n"
        "for plant in ('twin', 'analytic'):\n"
        "    env = SkiStuntEnv('twin-obstacle', plant, render_mode='rgb_array',\n"
        "                      config=EnvConfig(render_width=160, render_height=120))\n"
        "    env.reset(seed=0); env.step(np.array([2.5, 0.1], np.float32))\n"
        "    try:\n"
        "        f = env.render()\n"
        "    except RenderUnavailable as exc:\n"
        "        print(json.dumps(['unavailable', str(exc)])); raise SystemExit\n"
        "    out.append([list(f.shape), str(f.dtype), bool(f.std() > 5)]); env.close()\n"
        "print(json.dumps(out))"
    )
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip().splitlines()[-1]  # fmt: skip
    got = json.loads(res)
    if got[0] == "unavailable":
        pytest.skip(f"no offscreen OpenGL here: {got[1]}")
    assert got == [[[120, 160, 3], "uint8", True]] * 2
    assert SkiStuntEnv(render_mode=None).render() is None


# ---------------------------------------------------------------------- the safety filter
def _min_h_roll(env: gym.Env, seed: int, action: np.ndarray, n: int = 300) -> tuple[float, bool]:
    _, info = env.reset(seed=seed)
    h, rolled = info["h_roll"], False
    for _ in range(n):
        _, _, term, trunc, info = env.step(action)
        h, rolled = min(h, info["h_roll"]), rolled or info["rolled_over"]
        if term or trunc:
            break
    return h, rolled


@pytest.mark.parametrize(("scenario", "plant", "seeds"), [("twin-obstacle", "twin", (0, 1, 2)),
                                                          ("paper-a", "analytic", (0,))])  # fmt: skip
@pytest.mark.parametrize("obstacles", [True, False])
def test_filter_keeps_the_roll_barrier_where_the_raw_action_breaks_it(
    scenario: str, plant: str, seeds: tuple[int, ...], obstacles: bool
) -> None:
    """A policy that steers hard left leans the truck past the band's top (h_roll < 0,
    a rollover); through the wrapper h_roll >= 0 at every step, at the TRUE roll."""
    cfg = SafetyFilterConfig(obstacles=obstacles)
    for seed in seeds:
        raw_h, raw_rolled = _min_h_roll(SkiStuntEnv(scenario, plant), seed, HARD_LEFT)
        assert raw_h < 0 and raw_rolled
        safe_h, _ = _min_h_roll(SafetyFilterWrapper(SkiStuntEnv(scenario, plant), cfg), seed,
                                HARD_LEFT)  # fmt: skip
        assert safe_h >= 0.0, (seed, safe_h)


def test_filter_keeps_the_roll_barrier_under_random_actions() -> None:
    env = SafetyFilterWrapper(SkiStuntEnv())
    for seed in range(3):
        env.reset(seed=seed)
        for a in _random_actions(env, 300, seed):
            _, _, term, trunc, info = env.step(a)
            assert info["h_roll"] >= 0.0 and not info["rolled_over"]
            if term or trunc:
                break


def test_filter_keeps_a_straight_drive_off_the_obstacle() -> None:
    """twin-obstacle's obstacle stands nearly in the straight line: driven straight the truck
    hits it; through the wrapper it neither hits it nor rolls over in the whole 20 s."""
    straight = np.array([2.5, 0.0], dtype=np.float32)
    for seed in (0, 1):
        raw = _episode(SkiStuntEnv(), seed, np.tile(straight, (1000, 1)))
        assert raw[-1][2] and len(raw) < 200  # collision (or the roll that comes with it)
        env = SafetyFilterWrapper(SkiStuntEnv())
        env.reset(seed=seed)
        for _ in range(1000):
            _, _, term, trunc, info = env.step(straight)
            assert not (info["collided"] or info["rolled_over"])
            if term or trunc:
                break
        assert trunc and info["t"] == pytest.approx(20.0)


def _limits(obstacles: list[tuple[float, float, float]] = ()) -> SafetyLimits:
    from control.config import ControllerConfig

    return SafetyLimits.from_config(ControllerConfig(), TruckParams.paper_table1(), obstacles,
                                    speed_max=5.0, roll_max=math.radians(3.5))  # fmt: skip


def _state(
    roll_deg: float, roll_rate_deg_s: float, speed: float = 2.5, yaw: float = 0.0
) -> TruckState:
    return TruckState(t=0.0, x=0.0, y=0.0, yaw=yaw, roll=math.radians(roll_deg),
                      roll_rate=math.radians(roll_rate_deg_s), speed=speed, steer=0.0, yaw_rate=0.0,
                      x_dot=speed * math.cos(yaw), y_dot=speed * math.sin(yaw))  # fmt: skip


def test_filter_passes_a_safe_action_and_bounds_a_leaning_one() -> None:
    lim = _limits()
    calm = filter_action(_state(0.0, 0.0), 2.5, 0.05, lim)
    assert not calm.active and (calm.speed, calm.steer) == (2.5, 0.05)
    near = filter_action(_state(2.0, 15.0), 2.5, math.radians(30.0), lim)
    assert near.active and near.steer < 0.0 < math.radians(30.0)  # steer right to catch it
    assert near.u_yaw == near.hi and near.lo <= near.u_yaw
    # the filtered input satisfies the roll-angle HOCBF of the filter's band at that state
    p = lim.params
    s = _state(2.0, 15.0)
    top = lim.roll_max - SafetyFilterConfig().roll_margin
    from control.nominal import roll_accel

    h = roll_barrier(s.roll, top, p.phi_g)
    h_d = -2 * (s.roll + p.phi_g) * s.roll_rate
    h_dd = -2 * s.roll_rate**2 - 2 * (s.roll + p.phi_g) * roll_accel(p, s.roll, 2.5, near.u_yaw)
    assert h_dd + lim.roll_gains.k1 * h_d + lim.roll_gains.k0 * h >= -1e-9


def test_filter_brakes_head_on_and_steers_around_off_axis() -> None:
    ahead = _limits([(6.0, 0.0, 1.0)])  # dead ahead: the steering term vanishes
    f = filter_action(_state(0.0, 0.0, speed=3.0), 3.0, 0.0, ahead)
    assert f.braked and f.speed < 3.0
    assert f.speed >= SafetyFilterConfig().brake_floor
    off = _limits([(4.0, -0.8, 1.0)])  # right of the path: a gentle left turn clears it
    g = filter_action(_state(0.0, 0.0, speed=1.5), 1.5, 0.0, off)
    assert g.active and not g.braked and not g.infeasible
    assert g.u_yaw == g.lo > 0.0 and g.steer > 0.0 and g.speed == 1.5
    # closer and faster no left turn within the roll band clears it: the band's top, braking
    near = _limits([(4.0, -0.6, 1.0)])
    h = filter_action(_state(0.0, 0.0, speed=3.0), 3.0, 0.0, near)
    assert h.infeasible and h.braked and h.u_yaw == h.hi > 0.0
