"""The driving envs: API and errors, spawning, batched == single, rewards, traffic, solvability."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.envs.driving import SCENARIOS, DrivingState, make_driving_env, take_env
from scn.envs.driving.sim import box_corners, boxes_overlap
from scn.errors import ScnError


@functools.cache
def env_of(name: str, **overrides):
    return make_driving_env(name, **overrides)


@functools.cache
def jitted(name: str, method: str):
    return jax.jit(getattr(env_of(name), method))


def batch(name: str, n: int, seed: int = 0):
    return jitted(name, "reset_batch")(jax.random.split(jax.random.key(seed), n))


def far_traffic(state: DrivingState) -> DrivingState:
    """Every traffic car moved 1 km away (east) and stopped."""
    return state._replace(x=state.x + 1000.0, v=jnp.zeros_like(state.v))


# ----------------------------------------------------------------------------- API


def test_api_attributes():
    assert SCENARIOS == ("left_turn", "merge")
    for name in SCENARIOS:
        env = make_driving_env(name)
        assert env.obs_size == 52 and env.act_size == 1
        assert (env.action_low, env.action_high, env.dt) == (-1.0, 1.0, 0.1)
        assert env.max_steps == round(env.config.time_limit_s / 0.1)
    assert make_driving_env("merge", time_limit_s=12.0, observed_agents=4).obs_size == 38
    assert make_driving_env("merge", time_limit_s=12.0).max_steps == 120


@pytest.mark.parametrize(("args", "kwargs", "match"), [
    (("roundabout",), {}, "accepted: left_turn, merge"),
    (("merge",), {"num_trafic": 3}, "accepted: .*num_traffic"),
    (("merge",), {"num_lanes": 2}, "accepted:"),  # a left-turn parameter
    (("merge",), {"time_limit_s": -1.0}, "must be positive"),
    (("merge",), {"num_traffic": 2.5}, "must be an integer"),
    (("merge",), {"ego_spawn_speed": (5.0, 2.0)}, "low <= high"),
    (("merge",), {"close_penalty": float("nan")}, "finite"),
    (("left_turn",), {"num_traffic": 7}, "multiple of the 2 traffic lanes"),
    (("left_turn",), {"num_lanes": 3}, "1 or 2"),
    (("merge",), {"num_traffic": 40}, "ring_length"),
])
def test_bad_scenario_or_parameter_is_a_one_line_error(args, kwargs, match):
    with pytest.raises(ScnError, match=match) as e:
        make_driving_env(*args, **kwargs)
    assert "\n" not in str(e.value)


def test_reset_and_step_shapes_dtypes_and_state_is_arrays_only():
    env = env_of("left_turn")
    state, obs = jitted("left_turn", "reset")(jax.random.key(0))
    assert obs.shape == (52,) and obs.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(obs)))
    assert all(isinstance(leaf, jax.Array) for leaf in jax.tree.leaves(state))
    assert int(state.t) == 0 and float(state.time_s) == 0.0
    state, obs, reward, done, info = jitted("left_turn", "step")(state, jnp.array([0.5]))
    assert obs.shape == (52,) and reward.shape == () and done.shape == ()
    assert set(info) >= {"crash", "goal", "truncated", "progress"}
    assert all(info[k].dtype == jnp.bool_ for k in ("crash", "goal", "truncated"))
    assert int(state.t) == 1 and float(state.time_s) == pytest.approx(0.1)
    assert state.x.shape == (env.config.num_traffic,)


# ----------------------------------------------------------------------------- spawning


@pytest.mark.parametrize("name", SCENARIOS)
def test_reset_positions_and_speeds_within_their_regions(name):
    env = env_of(name)
    cfg, lanes = env.config, env.layout.traffic
    state, _ = batch(name, 512)
    s = np.asarray(state.s)
    assert s.min() >= cfg.ego_spawn_s[0] and s.max() <= cfg.ego_spawn_s[1]
    assert s.std() > 0.2 * (cfg.ego_spawn_s[1] - cfg.ego_spawn_s[0])  # spread, not constant
    v = np.asarray(state.ego_v)
    assert v.min() >= cfg.ego_spawn_speed[0] and v.max() <= cfg.ego_spawn_speed[1]
    lane_s, lat = (np.asarray(a) for a in lanes.coords(state.x, state.y))
    assert lane_s.min() >= cfg.ring_start and lane_s.max() < cfg.ring_start + cfg.ring_length
    assert np.abs(lat).max() <= cfg.traffic_lateral_jitter + 1e-5
    for field, bounds in [("v", cfg.traffic_spawn_speed), ("v0", cfg.traffic_desired_speed),
                          ("time_gap", cfg.traffic_time_gap),
                          ("standstill_gap", cfg.traffic_standstill_gap)]:
        a = np.asarray(getattr(state, field))
        assert a.min() >= bounds[0] and a.max() <= bounds[1], field
    # the ego sits on its track, heading along it; sin/cos match the headings
    np.testing.assert_allclose(state.ego_sin, np.sin(state.ego_heading), atol=1e-6)
    np.testing.assert_allclose(state.cos, np.cos(state.heading), atol=1e-6)
    # traffic in each lane keeps at least the spawn gap around its loop
    n = lanes.cars_per_lane
    for lane in range(len(lanes.lanes)):
        pos = np.sort(lane_s[lane * n:(lane + 1) * n], axis=0)
        gaps = np.diff(np.concatenate([pos, pos[:1] + cfg.ring_length]), axis=0)
        assert gaps.min() >= cfg.car_length + cfg.traffic_spawn_gap - 1e-3


def test_same_key_same_episode_and_different_keys_differ():
    reset, step = jitted("merge", "reset"), jitted("merge", "step")
    actions = jax.random.uniform(jax.random.key(9), (40, 1), minval=-1, maxval=1)

    def episode(key):
        state, obs = reset(key)
        out = [obs]
        for a in actions:
            state, obs, *_ = step(state, a)
            out.append(obs)
        return np.stack(out)

    np.testing.assert_array_equal(episode(jax.random.key(3)), episode(jax.random.key(3)))
    assert not np.allclose(episode(jax.random.key(3)), episode(jax.random.key(4)))


# ----------------------------------------------------------------------------- batched == single


N_SMALL = 64  # one batch size for the batched tests, so that they share compiled steps


@pytest.mark.parametrize("name", SCENARIOS)
def test_batched_step_equals_single_steps(name):
    n, steps = N_SMALL, 15
    keys = jax.random.split(jax.random.key(1), n)
    state_b, obs_b = jitted(name, "reset_batch")(keys)
    singles = [jitted(name, "reset")(k) for k in keys[:8]]
    np.testing.assert_allclose(obs_b[:8], np.stack([o for _, o in singles]), atol=1e-5)
    actions = jax.random.uniform(jax.random.key(2), (steps, n, 1), minval=-1.5, maxval=1.5)
    step_b, step_1 = jitted(name, "step_batch"), jitted(name, "step")
    states = [s for s, _ in singles[:8]]  # (four envs are compared, to keep the test short)
    for t in range(steps):
        state_b, obs_b, r_b, d_b, info_b = step_b(state_b, actions[t])
        for i in range(0, 8, 2):
            states[i], obs, r, d, info = step_1(states[i], actions[t, i])
            np.testing.assert_allclose(obs_b[i], obs, atol=1e-5)
            assert float(r_b[i]) == pytest.approx(float(r), abs=1e-5)
            assert bool(d_b[i]) == bool(d)
            for k in info:
                np.testing.assert_allclose(info_b[k][i], info[k], atol=1e-5)
            for a, b in zip(jax.tree.leaves(take_env(state_b, i)), jax.tree.leaves(states[i]),
                            strict=True):
                np.testing.assert_allclose(a, b, atol=1e-5)


def test_vmap_of_single_reset_matches_the_batched_path():
    name, n = "left_turn", N_SMALL
    keys = jax.random.split(jax.random.key(5), n)
    state_v, obs_v = jax.jit(jax.vmap(env_of(name).reset))(keys)
    state_b, obs_b = jitted(name, "reset_batch")(keys)
    np.testing.assert_allclose(obs_v, obs_b, atol=1e-5)
    for a, b in zip(jax.tree.leaves(state_v), jax.tree.leaves(state_b), strict=True):
        np.testing.assert_allclose(a, jnp.moveaxis(b, -1, 0), atol=1e-5)


def test_vmap_of_single_step_matches_the_batched_path():
    name, n = "left_turn", N_SMALL
    env = env_of(name)
    state_b, _ = jitted(name, "reset_batch")(jax.random.split(jax.random.key(5), n))
    state_v = jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0), state_b)  # batch first for vmap
    actions = jnp.full((n, 1), 0.4)
    vstep = jax.jit(jax.vmap(env.step))
    for _ in range(10):
        state_v, obs_v, r_v, _, _ = vstep(state_v, actions)
        state_b, obs_b, r_b, _, _ = jitted(name, "step_batch")(state_b, actions)
        np.testing.assert_allclose(obs_v, obs_b, atol=1e-5)
        np.testing.assert_allclose(r_v, r_b, atol=1e-5)
    assert state_v.x.shape == (n, env.config.num_traffic)  # vmap: batch first
    assert state_b.x.shape == (env.config.num_traffic, n)  # batched path: batch last


def _about_to_time_out(name):
    env = env_of(name)
    state, _ = jitted(name, "reset_batch")(jax.random.split(jax.random.key(5), N_SMALL))
    return state._replace(t=jnp.full(N_SMALL, env.max_steps - 1, jnp.int32))


def test_autoreset_step_batch_starts_new_episodes_where_done():
    name = "left_turn"
    state = _about_to_time_out(name)
    state = state._replace(t=state.t.at[0].set(3))  # env 0 is not done
    keys = jax.random.split(jax.random.key(6), N_SMALL)
    actions = jnp.full((N_SMALL, 1), 0.4)
    new, obs, reward, done, info = jitted(name, "autoreset_step_batch")(state, actions, keys)
    stepped, obs_step, reward_step, done_step, _ = jitted(name, "step_batch")(state, actions)
    fresh, fresh_obs = jitted(name, "reset_batch")(keys)
    np.testing.assert_array_equal(done, done_step)
    assert not bool(done[0]) and bool(jnp.all(info["truncated"][1:]))
    np.testing.assert_allclose(reward, reward_step, atol=1e-6)  # of the finished step
    np.testing.assert_allclose(obs[0], obs_step[0], atol=1e-6)  # env 0 just stepped
    np.testing.assert_allclose(obs[1:], fresh_obs[1:], atol=1e-6)  # the others start afresh
    assert int(new.t[0]) == 4 and int(jnp.max(new.t[1:])) == 0
    np.testing.assert_allclose(new.x[:, 1:], fresh.x[:, 1:])
    np.testing.assert_allclose(new.x[:, 0], stepped.x[:, 0])


@pytest.mark.parametrize("n_done", [4, 64])
def test_autoreset_spawning_only_done_envs_equals_spawning_all(n_done):
    # from 64 envs on, autoreset_step_batch spawns only the done ones when they are at most B/8
    name, n = "left_turn", N_SMALL
    env = env_of(name)
    state, _ = batch(name, n, seed=8)
    t = jnp.where(jnp.arange(n) % (n // n_done) == 0, env.max_steps - 1, 3)
    state = state._replace(t=t.astype(jnp.int32))
    keys = jax.random.split(jax.random.key(9), n)
    actions = jnp.zeros((n, 1))
    new, obs, _, done, _ = jitted(name, "autoreset_step_batch")(state, actions, keys)
    assert int(done.sum()) == n_done
    stepped, *_ = jitted(name, "step_batch")(state, actions)
    fresh, fresh_obs = jitted(name, "reset_batch")(keys)
    d = np.asarray(done)
    for a, s_, f in zip(jax.tree.leaves(new), jax.tree.leaves(stepped), jax.tree.leaves(fresh),
                        strict=True):
        np.testing.assert_allclose(a, np.where(d, f, s_), atol=1e-6)
    np.testing.assert_allclose(obs[d], fresh_obs[d], atol=1e-6)


def test_autoreset_step_single_env():
    name = "left_turn"
    env = env_of(name)
    state = take_env(_about_to_time_out(name), 1)
    key, action = jax.random.key(7), jnp.array([0.4])
    new, obs, _, done, info = jax.jit(env.autoreset_step)(state, action, key)
    _, fresh_obs = jitted(name, "reset")(key)
    assert bool(done) and bool(info["truncated"]) and int(new.t) == 0
    np.testing.assert_allclose(obs, fresh_obs, atol=1e-6)


# ----------------------------------------------------------------------------- actions


def test_actions_are_clipped_and_nan_is_coasting():
    state, _ = jitted("merge", "reset")(jax.random.key(0))
    step = jitted("merge", "step")

    def after(a):
        return step(state, jnp.array([a], jnp.float32))

    for big, edge in [(5.0, 1.0), (-7.0, -1.0)]:
        _, o_big, r_big, *_ = after(big)
        _, o_edge, r_edge, *_ = after(edge)
        np.testing.assert_array_equal(o_big, o_edge)
        assert float(r_big) == float(r_edge)
    _, o_nan, r_nan, _, info_nan = after(np.nan)
    _, o_zero, r_zero, _, info_zero = after(0.0)
    np.testing.assert_array_equal(o_nan, o_zero)
    assert float(r_nan) == float(r_zero) and bool(jnp.all(jnp.isfinite(o_nan)))
    assert bool(info_nan["nan_action"]) and not bool(info_zero["nan_action"])
    # acceleration scale: +1 -> ego_max_accel, -1 -> ego_max_brake
    cfg = env_of("merge").config
    assert float(after(1.0)[0].accel) == pytest.approx(cfg.ego_max_accel, abs=1e-3)
    assert float(after(-0.5)[0].accel) == pytest.approx(-0.5 * cfg.ego_max_brake, abs=1e-3)


# ----------------------------------------------------------------------------- rewards


def _alone(name: str, s: float, v: float) -> DrivingState:
    """A single-env state with the ego on its track at arc length s, speed v, traffic far."""
    env = env_of(name)
    state, _ = jitted(name, "reset")(jax.random.key(0))
    fx, fy, h = env.layout.track.point_at(jnp.float32(s))
    wb = env.config.wheelbase
    return far_traffic(state)._replace(
        ego_x=fx - wb * jnp.cos(h), ego_y=fy - wb * jnp.sin(h), ego_heading=h,
        ego_sin=jnp.sin(h), ego_cos=jnp.cos(h), ego_v=jnp.float32(v), s=jnp.float32(s),
        cte=jnp.float32(0.0), track_heading=h)


def _step(name, state, a=0.0):
    return jitted(name, "step")(state, jnp.array([a], jnp.float32))


def _ego_centre(env, state):
    hw = 0.5 * env.config.wheelbase
    return (state.ego_x + hw * state.ego_cos, state.ego_y + hw * state.ego_sin)


def _place_car(env, state, offset_forward, offset_left=0.0, heading_offset=0.0):
    """Traffic car 0 (stopped) with its centre at the given offset in the ego's frame."""
    cx, cy = _ego_centre(env, state)
    c, s = state.ego_cos, state.ego_sin
    px, py = cx + offset_forward * c - offset_left * s, cy + offset_forward * s + offset_left * c
    h = state.ego_heading + heading_offset
    hw = 0.5 * env.config.wheelbase
    return state._replace(x=state.x.at[0].set(px - hw * jnp.cos(h)),
                          y=state.y.at[0].set(py - hw * jnp.sin(h)),
                          heading=state.heading.at[0].set(h),
                          sin=state.sin.at[0].set(jnp.sin(h)), cos=state.cos.at[0].set(jnp.cos(h)),
                          v=state.v.at[0].set(0.0))


@pytest.mark.parametrize("name", SCENARIOS)
def test_progress_reward_alone_at_cruise_speed(name):
    env = env_of(name)
    state = _alone(name, 5.0, 8.0)
    new, _, reward, done, _ = _step(name, state)
    per_metre = env.config.progress_reward / env.layout.goal_s
    assert not bool(done)
    assert float(new.s - state.s) == pytest.approx(0.8, abs=0.01)
    assert float(reward) == pytest.approx(per_metre * float(new.s - state.s), rel=1e-4)


def test_slow_and_fast_penalties():
    cfg = env_of("merge").config
    _, _, reward, *_ = _step("merge", _alone("merge", 5.0, 0.0))
    assert float(reward) == pytest.approx(-cfg.slow_penalty, abs=1e-6)  # standstill, no progress
    state = _alone("merge", 5.0, 2.0)
    new, _, reward, *_ = _step("merge", state)
    per_metre = cfg.progress_reward / env_of("merge").layout.goal_s
    expected = per_metre * float(new.s - state.s) - cfg.slow_penalty * (1 - 2.0 / cfg.slow_speed)
    assert float(reward) == pytest.approx(expected, rel=1e-4)
    state = _alone("merge", 5.0, 15.0)
    new, _, reward, *_ = _step("merge", state)
    expected = per_metre * float(new.s - state.s) - cfg.fast_penalty * (15.0 - cfg.speed_limit)
    assert float(reward) == pytest.approx(expected, rel=1e-4)


def test_too_close_penalty():
    env, cfg = env_of("merge"), env_of("merge").config
    base = _alone("merge", 5.0, 8.0)
    _, _, r_free, *_ = _step("merge", base)
    # a stopped car 8 m ahead (bumper gap 3.5 m < close_gap) in the ego's band; after the step
    # (0.8 m travelled) the gap is about 2.7 m
    near = _place_car(env, base, 8.0)
    new, _, r_near, _, info = _step("merge", near)
    assert not bool(info["crash"])
    gap = float(jnp.hypot(*(jnp.array(_ego_centre(env, new)) - jnp.array(
        [new.x[0] + 1.35 * new.cos[0], new.y[0] + 1.35 * new.sin[0]])))) - cfg.car_length
    assert float(r_free - r_near) == pytest.approx(cfg.close_penalty * (1 - gap / cfg.close_gap),
                                                   abs=1e-4)
    # the same car beside the ego in the next lane over (4 m to the left) is not "close"
    beside = _place_car(env, base, 0.0, 4.0)
    _, _, r_beside, *_ = _step("merge", beside)
    assert float(r_beside) == pytest.approx(float(r_free), abs=1e-6)


@pytest.mark.parametrize("name", SCENARIOS)
def test_crash_ends_the_episode_with_the_crash_reward(name):
    env = env_of(name)
    state = _place_car(env, _alone(name, 5.0, 5.0), 3.0, 0.5, 0.3)  # overlapping boxes
    _, _, reward, done, info = _step(name, state)
    assert bool(info["crash"]) and bool(done) and not bool(info["goal"])
    assert float(reward) < env.config.crash_reward + 1.0
    assert float(reward) > env.config.crash_reward - 2.0  # the small terms ride along


@pytest.mark.parametrize("name", SCENARIOS)
def test_goal_ends_the_episode_with_the_goal_reward(name):
    env = env_of(name)
    state = _alone(name, env.layout.goal_s - 0.5, 8.0)
    _, _, reward, done, info = _step(name, state)
    assert bool(info["goal"]) and bool(done) and not bool(info["crash"])
    assert float(reward) == pytest.approx(env.config.goal_reward, abs=1.0)
    assert float(info["progress"]) >= env.layout.goal_s


def test_obs_entries_for_a_crafted_state():
    env = env_of("merge")
    state = _place_car(env, _alone("merge", 10.0, 5.0), 20.0, 1.0, 0.1)
    obs = np.asarray(jitted("merge", "_observe")(state))
    lay = env.layout
    assert obs[0] == pytest.approx(0.5)  # 5 m/s / 10
    assert obs[2] == pytest.approx(10.0 / lay.goal_s, rel=1e-5)
    assert obs[3] == pytest.approx((lay.conflict_s - 10.0) / 50.0, rel=1e-5)
    assert obs[4] == pytest.approx((lay.goal_s - 10.0) / 100.0, rel=1e-5)
    assert obs[5] == pytest.approx(0.0)  # straight ramp under the ego
    agent = obs[10:17]  # the only car in range
    np.testing.assert_allclose(agent[:2], [20.0 / 60.0, 1.0 / 60.0], atol=1e-5)
    np.testing.assert_allclose(agent[2:4], [-0.5, 0.0], atol=1e-5)  # stopped: -v_ego forward
    np.testing.assert_allclose(agent[4:6], [np.cos(0.1), np.sin(0.1)], atol=1e-5)
    assert agent[6] == 1.0
    np.testing.assert_array_equal(obs[17:], 0.0)  # every other slot absent


@pytest.mark.parametrize("name", SCENARIOS)
def test_approaching_agents_come_first_then_receding_ones_nearest_first(name):
    _, obs = batch(name, 256, seed=3)
    obs = np.asarray(obs)
    agents = obs[:, 10:].reshape(256, 6, 7)
    dist = np.hypot(agents[..., 0], agents[..., 1])
    receding = np.sum(agents[..., 0:2] * agents[..., 2:4], axis=-1) > 0  # ego frame: pos . vel
    present = agents[..., 6] == 1
    assert present.any(axis=1).mean() > 0.9  # usually someone is within sensing range
    assert (present & receding).any() and (present & ~receding).any()
    for d, rec, p in zip(dist, receding, present, strict=True):
        assert np.all(p[: p.sum()])  # present slots first
        rec, d = rec[p], d[p]
        assert np.all(np.diff(rec.astype(int)) >= 0)  # approaching before receding
        for group in (~rec, rec):
            assert np.all(np.diff(d[group]) >= -1e-6)  # nearest first within each


# ----------------------------------------------------------------------------- traffic alone


def _all_pairs_overlap(env, state) -> jax.Array:
    """[B] any pair of traffic boxes overlapping (every pair, the test's own check)."""
    hw = 0.5 * env.config.wheelbase
    cx, cy = state.x + hw * state.cos, state.y + hw * state.sin
    half = (0.5 * env.config.car_length, 0.5 * env.config.car_width)
    hit = boxes_overlap(cx[:, None], cy[:, None], state.sin[:, None], state.cos[:, None],
                        cx[None], cy[None], state.sin[None], state.cos[None], half)
    m = cx.shape[0]
    off_diagonal = ~np.eye(m, dtype=bool)[..., None]
    return jnp.any(hit & off_diagonal, axis=(0, 1))


@pytest.mark.parametrize("name", SCENARIOS)
def test_traffic_alone_never_collides(name):
    env, n = env_of(name), 256
    state, _ = batch(name, n, seed=11)
    # the ego parked far away: only traffic moves (done flags are ignored; nobody resets)
    state = state._replace(ego_x=state.ego_x + 1e4, ego_y=state.ego_y - 1e4,
                           ego_v=jnp.zeros(n))

    @jax.jit
    def run(state):
        def body(carry, _):
            state, hit = carry
            state, *_ = env.step_batch(state, -jnp.ones((n, 1)))
            return (state, hit | _all_pairs_overlap(env, state)), None

        init = (state, _all_pairs_overlap(env, state))
        return jax.lax.scan(body, init, None, length=env.max_steps)[0]

    final, hit = run(state)
    assert not bool(jnp.any(hit))
    # traffic keeps moving and its lane (lane keeping), and stays on its loop
    lane_s, lat = env.layout.traffic.coords(final.x, final.y)
    assert float(jnp.abs(lat).max()) < 0.1
    assert float(final.v.mean()) > 5.0
    assert float(lane_s.min()) >= env.config.ring_start - 2.0


# ----------------------------------------------------------------------------- solvability


def _time_to(d, v, a=3.0, vmax=15.0):
    """Time to cover distance d >= 0 from speed v accelerating at a up to vmax."""
    d = jnp.maximum(d, 0.0)
    t_acc = (vmax - v) / a
    d_acc = v * t_acc + 0.5 * a * t_acc ** 2
    return jnp.where(d <= d_acc, (-v + jnp.sqrt(v * v + 2 * a * d)) / a,
                     t_acc + (d - d_acc) / vmax)


def _stop_at(env, s, v, s_stop, cruise_speed):
    """Cruise towards s_stop and brake to stand there."""
    room = s_stop - s
    need = v * v / (2 * jnp.maximum(room, 0.1))
    brake = -jnp.clip(need / env.config.ego_max_brake, 0.0, 1.0)
    cruise = 0.5 * jnp.clip(cruise_speed - v, -1.0, 1.0)
    return jnp.where(need > 1.0, brake, jnp.where(room < 0.5, -1.0, cruise))


def _conflict_table(env):
    """Per traffic car [4, M]: the ego arc lengths [e0, e1] where its box can touch the car's lane
    band and the lane coordinates [z0, z1] of the car centre where the car can touch the ego."""
    cfg, lay = env.config, env.layout
    s = np.arange(0.0, lay.track.length, 0.05, dtype=np.float32)
    fx, fy, h = (np.asarray(a) for a in lay.track.point_at(jnp.asarray(s)))
    cx, cy = fx - 0.5 * cfg.wheelbase * np.cos(h), fy - 0.5 * cfg.wheelbase * np.sin(h)
    rows = []
    for lane in lay.traffic.lanes:
        z = np.arange(-30, 30, 0.1, dtype=np.float32)
        px = lane.origin[0] + z * np.cos(lane.heading)
        py = lane.origin[1] + z * np.sin(lane.heading)
        hit = np.asarray(boxes_overlap(
            cx[:, None], cy[:, None], np.sin(h)[:, None], np.cos(h)[:, None], px[None], py[None],
            np.sin(lane.heading), np.cos(lane.heading),
            (0.5 * cfg.car_length + 0.3, 0.5 * cfg.car_width + 0.4)))
        e, zz = s[hit.any(1)], z[hit.any(0)]
        rows += [(e.min(), e.max(), zz.min(), zz.max())] * lay.traffic.cars_per_lane
    return np.array(rows, np.float32).T


def left_turn_gap_policy(env, table):
    """Wait before the conflict zone; go when every oncoming car either clears its part of the
    zone before the ego gets there or arrives after the ego has left (0.3 s margins)."""
    lay, lanes = env.layout, env.layout.traffic
    ox = np.array([ln.origin[0] for ln in lanes.lanes]).repeat(lanes.cars_per_lane)[:, None]
    oy = np.array([ln.origin[1] for ln in lanes.lanes]).repeat(lanes.cars_per_lane)[:, None]
    e0, e1, z0, z1 = (a[:, None] for a in table)

    def policy(st):
        ux, uy = lanes.direction(1)
        c = (st.x - ox) * ux + (st.y - oy) * uy + 0.5 * env.config.wheelbase  # car centres
        v = jnp.maximum(st.v, 0.1)
        s, ev = st.s[None], st.ego_v[None]
        t_in, t_out = _time_to(e0 - s, ev), _time_to(e1 - s, ev)
        safe = (((z1 - c) / v < t_in - 0.3) | ((z0 - c) / v > t_out + 0.3) | (c > z1)
                | (s > e1))
        go = jnp.all(safe, axis=0) | (st.s >= lay.conflict_s)
        a_go = jnp.where(st.s > lay.conflict_end_s + 2, jnp.clip(10.0 - st.ego_v, -1, 1), 1.0)
        return jnp.where(go, a_go, _stop_at(env, st.s, st.ego_v, lay.conflict_s - 0.5, 5.0))

    return policy


def merge_gap_policy(env):
    """Pick the earliest gap (between a car and its follower, at least 22 m centre to centre)
    that a constant acceleration brings the ego into, at the merge point and at the gap's speed;
    without one, wait well before the ramp's end; follow the leader (IDM) once in the lane."""
    cfg, lay = env.config, env.layout
    hwb, length = 0.5 * cfg.wheelbase, cfg.car_length

    def to_action(acc):
        return jnp.clip(jnp.where(acc >= 0, acc / cfg.ego_max_accel, acc / cfg.ego_max_brake),
                        -1, 1)

    def policy(st):
        c, ev = st.x + hwb, st.ego_v
        in_lane = st.s >= lay.conflict_end_s
        follower_c = jnp.roll(c, -1, axis=0)  # car j + 1 follows car j
        follower_v = jnp.maximum(jnp.roll(st.v, -1, axis=0), 0.5)
        gap = jnp.mod(c - follower_c, cfg.ring_length)
        aim = follower_c + jnp.minimum(10.0, gap / 2)
        arrive = (-hwb - aim) / follower_v  # when the aim point reaches the merge point
        dist = jnp.maximum(lay.turn_end_s - st.s, 0.0)[None]
        t = jnp.maximum(arrive, 0.3)
        a_req = 2 * (dist - ev[None] * t) / t ** 2
        v_end = ev[None] + a_req * t
        ok = ((gap >= 22.0) & (arrive > 0.3) & (a_req < 2.5) & (a_req > -4.0)
              & (jnp.abs(v_end - follower_v) < 2.5) & (v_end <= 14.0))
        first = jnp.where(ok, arrive, 1e9)
        pick = (first == first.min(axis=0)[None]) & ok
        a_plan = jnp.sum(jnp.where(pick, a_req, 0.0), 0) / jnp.maximum(pick.sum(0), 1)
        ego_c = jnp.where(in_lane, st.ego_x + hwb * st.ego_cos, st.s - lay.turn_end_s - hwb)
        d = c - ego_c[None]
        d_lead = jnp.min(jnp.where(d > 0, d, 1e4), axis=0)
        v_lead = jnp.sum(jnp.where(d == d_lead[None], st.v, 0.0), axis=0)
        s_star = jnp.maximum(3.0 + ev * 1.2 + ev * (ev - v_lead) / 6.0, 3.0)
        a_idm = 3.0 * (1 - (ev / 11.0) ** 4 - (s_star / jnp.maximum(d_lead - length, 0.1)) ** 2)
        wait = jnp.minimum(_stop_at(env, st.s, ev, lay.conflict_s - 15.0, 6.0), 0.0)
        committed = st.s >= lay.conflict_s - 0.5
        return jnp.where(in_lane, to_action(a_idm), jnp.where(
            ok.any(0), to_action(a_plan), jnp.where(committed, to_action(a_idm), wait)))

    return policy


@functools.cache
def _rollout(name: str, n: int):
    """Jitted: (policy name) -> per-env (return, crash, goal, truncated) of one episode each."""
    env = env_of(name)
    gap = (left_turn_gap_policy(env, _conflict_table(env)) if name == "left_turn"
           else merge_gap_policy(env))
    policies = {"full_throttle": lambda st, k: jnp.ones_like(st.s),
                "brake": lambda st, k: -jnp.ones_like(st.s),
                "random": lambda st, k: jax.random.normal(k, st.s.shape),
                "gap": lambda st, k: gap(st)}

    def run(policy, keys):
        state, _ = env.reset_batch(keys)

        def body(carry, k):
            state, ret, done, crash, goal, trunc = carry
            new, _, r, d, info = env.step_batch(state, policy(state, k)[:, None])
            live = ~done
            ret = ret + jnp.where(live, r, 0.0)
            crash, goal = crash | (live & info["crash"]), goal | (live & info["goal"])
            trunc = trunc | (live & info["truncated"])
            return (new, ret, done | d, crash, goal, trunc), None

        z = jnp.zeros(n, bool)
        (_, ret, _, crash, goal, trunc), _ = jax.lax.scan(
            body, (state, jnp.zeros(n), z, z, z, z), jax.random.split(keys[0], env.max_steps))
        return ret, crash, goal, trunc

    return {k: jax.jit(functools.partial(run, p)) for k, p in policies.items()}


@pytest.mark.parametrize("name", SCENARIOS)
def test_full_throttle_crashes_often_and_does_not_solve_the_task(name):
    keys = jax.random.split(jax.random.key(21), 256)
    ret, crash, goal, _ = (np.asarray(a) for a in _rollout(name, 256)["full_throttle"](keys))
    # 1000 episodes (benchmarks/driving_reference_policies.py): 0.92 (left turn), 0.95 (merge)
    assert crash.mean() >= 0.35
    assert ret.mean() < 50
    assert np.all((ret > 50) == goal)  # a return above 50 means the goal, without a crash


@pytest.mark.parametrize("name", SCENARIOS)
def test_waiting_forever_times_out_with_a_negative_return(name):
    keys = jax.random.split(jax.random.key(21), 256)
    ret, crash, goal, trunc = (np.asarray(a) for a in _rollout(name, 256)["brake"](keys))
    assert trunc.all() and not crash.any() and not goal.any()
    assert ret.max() < 0


@pytest.mark.parametrize("name", SCENARIOS)
def test_a_scripted_gap_policy_solves_most_episodes(name):
    keys = jax.random.split(jax.random.key(22), 256)
    ret, crash, goal, _ = (np.asarray(a) for a in _rollout(name, 256)["gap"](keys))
    # 1000 episodes (benchmarks/driving_reference_policies.py): 0.96 (left turn), 0.91 (merge)
    assert (ret > 50).mean() >= 0.7
    assert np.all((ret > 50) == goal)
    assert crash.mean() <= 0.1


def test_left_turn_needs_a_gap():
    """Issue 18's bar over 512 episodes, with margin (1000 episodes, docs/driving.md: full
    throttle 0.08, random 0.04, brake 0, gap policy 0.96 reach the goal)."""
    keys = jax.random.split(jax.random.key(23), 512)
    goal = {k: np.asarray(f(keys)[2]).mean() for k, f in _rollout("left_turn", 512).items()}
    assert goal["full_throttle"] <= 0.13
    assert goal["brake"] == 0.0
    assert goal["random"] <= 0.08
    assert goal["gap"] >= 0.85


def test_render_free_state_is_single_env_pytree():
    state, _ = batch("merge", 4)
    one = take_env(state, 2)
    assert one.s.shape == () and one.x.shape == (env_of("merge").config.num_traffic,)
    corners = box_corners(float(one.ego_x), float(one.ego_y), float(one.ego_heading), 2.25, 0.9)
    assert corners.shape == (4, 2)
