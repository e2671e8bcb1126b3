"""Driving simulator primitives: fast math, bicycle model, tracks, Stanley, IDM, boxes, noise."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.envs.driving import sim
from scn.envs.driving.sim import (
    Lane,
    Track,
    TrafficLanes,
    approx_normal,
    arctan,
    bicycle_step,
    boxes_overlap,
    hash_bits,
    idm_accel,
    materialize,
    sin_cos,
    stanley_steer,
    stream_key,
    tan,
    uniform_bytes,
    uniform_halves,
)

WB = 2.7


def test_fast_math_matches_numpy():
    x = np.linspace(-60, 60, 200_001).astype(np.float32)
    s, c = jax.jit(sin_cos)(x)
    np.testing.assert_allclose(s, np.sin(x.astype(np.float64)), atol=3e-7)
    np.testing.assert_allclose(c, np.cos(x.astype(np.float64)), atol=3e-7)
    z = np.concatenate([np.linspace(-1e3, 1e3, 100_001), np.linspace(-3, 3, 100_001)])
    z = z.astype(np.float32)
    np.testing.assert_allclose(jax.jit(arctan)(z), np.arctan(z.astype(np.float64)), atol=3e-7)
    d = np.linspace(-np.pi / 4, np.pi / 4, 10_001).astype(np.float32)
    np.testing.assert_allclose(jax.jit(tan)(d), np.tan(d.astype(np.float64)), rtol=1e-6,
                               atol=1e-7)
    np.testing.assert_allclose(sim.wrap_angle(jnp.float32(3 * np.pi + 0.5)), -np.pi + 0.5,
                               atol=1e-5)


def test_materialize_keeps_values():
    tree = (jnp.array([1.5, np.nan, -np.inf]), jnp.array([-7, 0, 2**31 - 1], jnp.int32),
            jnp.array([0, 2**32 - 1], jnp.uint32), jnp.array([True, False]))
    out = jax.jit(materialize)(tree)
    for a, b in zip(tree, out, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _drive(x, y, h, v, steps, accel=0.0, steer=0.0, dt=sim.DT, v_max=20.0):
    """``steps`` bicycle steps under constant controls: the final (x, y, h, sin, cos, v)."""
    def step(carry, _):
        return bicycle_step(*carry, accel, steer, WB, v_max, dt), None

    init = tuple(jnp.float32(a) for a in (x, y, h, np.sin(h), np.cos(h), v))
    # bicycle_step takes (x, y, heading, sin, cos, v) and returns (x, y, heading, sin, cos, v)
    out, _ = jax.lax.scan(step, init, None, length=steps)
    return out


def test_bicycle_straight_line_constant_speed():
    h0 = 0.3
    x, y, h, s, c, v = _drive(1.0, 2.0, h0, 5.0, 100)
    np.testing.assert_allclose([x, y], [1 + 50 * np.cos(h0), 2 + 50 * np.sin(h0)], atol=2e-3)
    np.testing.assert_allclose([h, v], [h0, 5.0], atol=1e-6)
    np.testing.assert_allclose([s, c], [np.sin(h0), np.cos(h0)], atol=1e-6)


def test_bicycle_constant_steer_gives_circle_of_radius_l_over_tan():
    steer, v, dt = 0.2, 4.0, 0.002
    radius = WB / np.tan(steer)
    n = int(2 * np.pi * radius / v / dt)  # one lap

    def step(carry, _):
        carry = bicycle_step(*carry, 0.0, steer, WB, 20.0, dt)
        return carry, carry[:2]

    init = tuple(jnp.float32(a) for a in (0.0, 0.0, 0.0, 0.0, 1.0, v))
    _, (xs, ys) = jax.lax.scan(step, init, None, length=n)
    pts = np.stack([xs, ys], 1)[::10].astype(np.float64)
    # least-squares circle fit: x^2 + y^2 + D x + E y + F = 0
    A = np.c_[pts, np.ones(len(pts))]
    D, E, F = np.linalg.lstsq(A, -(pts ** 2).sum(1), rcond=None)[0]
    fitted = np.sqrt(D ** 2 / 4 + E ** 2 / 4 - F)
    assert fitted == pytest.approx(radius, rel=2e-3)
    # a left turn from heading 0: the centre is at (0, R)
    np.testing.assert_allclose([-D / 2, -E / 2], [0.0, radius], atol=0.05 * radius)


def test_bicycle_carried_sin_cos_stay_with_the_heading():
    _, _, h, s, c, _ = _drive(0.0, 0.0, 0.2, 8.0, 1000, steer=0.3)  # 100 s of hard turning
    assert abs(float(s) - np.sin(float(h))) < 1e-5 and abs(float(c) - np.cos(float(h))) < 1e-5
    assert abs(float(s * s + c * c) - 1.0) < 1e-6


def test_bicycle_speed_is_clamped_no_reversing():
    *_, v = _drive(0.0, 0.0, 0.0, 1.0, 20, accel=-5.0)
    assert float(v) == 0.0
    *_, v = _drive(0.0, 0.0, 0.0, 9.0, 50, accel=3.0, v_max=10.0)
    assert float(v) == pytest.approx(10.0)
    x, *_ = _drive(0.0, 0.0, 0.0, 4.0, 30, accel=-2.0)  # stops after 2 s and 4 m
    assert float(x) == pytest.approx(4.0, abs=1e-4)


def _turn_track(radius=10.0):
    return Track.from_pieces((0.0, 0.0), 0.0, [("line", 20.0), ("arc", radius, np.pi / 2, 32),
                                               ("line", 20.0)])


def test_track_projection_straight_and_arc():
    track = _turn_track()
    s, cte, h, k = track.project(jnp.array([5.0, 5.0]), jnp.array([1.5, -2.0]))
    np.testing.assert_allclose(s, [5.0, 5.0], atol=1e-5)
    np.testing.assert_allclose(cte, [1.5, -2.0], atol=1e-5)  # left of the track is positive
    np.testing.assert_allclose(h, [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(k, [0.0, 0.0], atol=1e-6)
    # on the arc (centre (20, 10)), 30 degrees in, 1 m outside the circle (to the right)
    a = np.pi / 6
    px, py = 20 + 11 * np.sin(a), 10 - 11 * np.cos(a)
    s, cte, h, k = track.project(jnp.float32(px), jnp.float32(py))
    assert float(s) == pytest.approx(20 + 10 * a, abs=0.02)
    assert float(cte) == pytest.approx(-1.0, abs=0.01)
    assert float(h) == pytest.approx(a, abs=2e-3)
    assert float(k) == pytest.approx(0.1, rel=0.01)
    assert track.length == pytest.approx(40 + 10 * np.pi / 2, rel=1e-3)


def test_track_point_at_round_trip_and_curvature_at():
    track = _turn_track()
    s = jnp.linspace(0.0, track.length, 97)
    x, y, h = track.point_at(s)
    s2, cte, h2, _ = track.project(x, y)
    np.testing.assert_allclose(s2, s, atol=2e-3)
    np.testing.assert_allclose(cte, 0.0, atol=1e-4)
    np.testing.assert_allclose(sim.wrap_angle(h2 - h), 0.0, atol=1e-4)
    k = track.curvature_at(jnp.array([5.0, 25.0, 35.0, 45.0]))
    np.testing.assert_allclose(k, [0.0, 0.1, 0.1, 0.0], rtol=0.01, atol=1e-6)


def _follow(track, x, y, h, v, seconds):
    """Stanley + bicycle along ``track`` at constant speed; returns the front axle's cte."""
    s, c = np.sin(h), np.cos(h)

    def step(carry, _):
        x, y, h, s, c = carry
        _, cte, th, _ = track.project(x + WB * c, y + WB * s)
        steer = stanley_steer(sim.wrap_angle(th - h), cte, v, 2.5, 1.0, 0.6)
        x, y, h, s, c, _ = bicycle_step(x, y, h, s, c, v, 0.0, steer, WB, 20.0)
        return (x, y, h, s, c), cte

    init = tuple(jnp.float32(a) for a in (x, y, h, s, c))
    _, ctes = jax.lax.scan(step, init, None, length=int(seconds / sim.DT))
    return ctes


def test_stanley_converges_onto_straight_track():
    track = Track.from_pieces((0.0, 0.0), 0.0, [("line", 200.0)])
    ctes = np.asarray(_follow(track, 0.0, 2.0, 0.0, 8.0, 6.0))
    assert abs(ctes[0]) == pytest.approx(2.0, abs=1e-3)
    assert np.abs(ctes[-10:]).max() < 0.02


def test_stanley_converges_onto_curved_track():
    # a full circle of radius 15 m, started 2 m outside it and 0.2 rad off its heading
    track = Track.from_pieces((0.0, 0.0), 0.0, [("arc", 15.0, 2 * np.pi, 128)])
    ctes = np.asarray(_follow(track, -WB, -2.0, 0.2, 6.0, 8.0))
    assert abs(ctes[0]) > 1.0
    # a few cm remain at 10 Hz on a 15 m circle (the discrete-time lag of the steering)
    assert np.abs(ctes[-20:]).max() < 0.1


def test_idm_free_road_approaches_desired_speed():
    v0, a_max, b = 12.0, 1.5, 2.0

    def step(v, _):
        a = idm_accel(v, v0, 1e5, 0.0, 1.2, 2.0, a_max, b)
        return jnp.clip(v + a * sim.DT, 0.0, None), None

    v, _ = jax.lax.scan(step, jnp.float32(2.0), None, length=900)
    assert float(v) == pytest.approx(v0, rel=0.02)
    assert float(v) < v0  # approaches from below, never overshoots


def test_idm_stops_at_standstill_gap_behind_stopped_leader():
    s0 = 2.5

    def step(carry, _):
        pos, v = carry
        gap = 100.0 - pos  # the stopped leader's rear bumper at 100 m
        a = idm_accel(v, 13.0, gap, v - 0.0, 1.4, s0, 1.5, 2.0)
        v_new = jnp.clip(v + a * sim.DT, 0.0, None)
        return (pos + 0.5 * (v + v_new) * sim.DT, v_new), None

    (pos, v), _ = jax.lax.scan(step, (jnp.float32(0.0), jnp.float32(10.0)), None, length=600)
    assert float(100.0 - pos) == pytest.approx(s0, abs=0.3)
    assert float(v) < 0.05


HALF = (2.25, 0.9)


@pytest.mark.parametrize(("b", "overlap"), [
    ((0.0, 0.0, 0.0), True),  # same place
    ((4.0, 0.5, 0.0), True),  # overlapping bumpers
    ((4.5, 0.0, 0.0), False),  # bumper to bumper, touching
    ((0.0, 1.8, 0.0), False),  # side by side, touching
    ((0.0, 1.79, 0.0), True),
    ((5.0, 0.0, 0.0), False),  # apart
    ((0.0, 2.0, np.pi / 2), True),  # T-bone: b across a's side
    ((4.3, 2.6, np.pi / 4), False),  # rotated, bounding boxes overlap but the boxes do not
    ((3.0, 1.2, np.pi / 4), True),  # rotated, a corner inside
])
def test_boxes_overlap_separating_axes(b, overlap):
    bx, by, bh = b
    out = boxes_overlap(0.0, 0.0, 0.0, 1.0, bx, by, np.sin(bh), np.cos(bh), HALF)
    assert bool(out) is overlap
    # symmetric, and invariant to a common rotation and translation
    assert bool(boxes_overlap(bx, by, np.sin(bh), np.cos(bh), 0.0, 0.0, 0.0, 1.0, HALF)) is overlap
    r = 0.7
    rx, ry = bx * np.cos(r) - by * np.sin(r) + 3.0, bx * np.sin(r) + by * np.cos(r) - 1.0
    assert bool(boxes_overlap(3.0, -1.0, np.sin(r), np.cos(r), rx, ry, np.sin(bh + r),
                              np.cos(bh + r), HALF)) is overlap


def test_separating_axes_agree_with_point_sampling():
    # random poses of b around a: wherever a sampled point of one box lies inside the other the
    # test must say overlap; where it says overlap, samples must find it (but for slivers)
    rng = np.random.default_rng(0)
    u, v = (g.ravel() for g in np.meshgrid(np.linspace(-1, 1, 31), np.linspace(-1, 1, 31)))
    disagree = 0
    for _ in range(400):
        bx, by, bh = rng.uniform(-6, 6), rng.uniform(-4, 4), rng.uniform(-np.pi, np.pi)
        out = bool(boxes_overlap(0.0, 0.0, 0.0, 1.0, bx, by, np.sin(bh), np.cos(bh), HALF))
        c, s = np.cos(bh), np.sin(bh)
        px, py = bx + u * HALF[0] * c - v * HALF[1] * s, by + u * HALF[0] * s + v * HALF[1] * c
        in_a = (np.abs(px) < HALF[0]) & (np.abs(py) < HALF[1])
        qx, qy = u * HALF[0] - bx, v * HALF[1] - by  # a's samples in b's frame
        in_b = (np.abs(qx * c + qy * s) < HALF[0]) & (np.abs(-qx * s + qy * c) < HALF[1])
        sampled = bool(in_a.any() or in_b.any())
        if sampled:
            assert out
        disagree += out != sampled
    assert disagree <= 8


def test_traffic_lanes_coordinates_and_leaders():
    lanes = TrafficLanes((Lane((-1.75, 0.0), -np.pi / 2), Lane((-5.25, 0.0), -np.pi / 2)), 3)
    x = jnp.array([-1.75, -1.75, -1.75, -5.0, -5.25, -5.25])
    y = jnp.array([-10.0, 0.0, 10.0, -10.0, 0.0, 10.0])
    s, cte = lanes.coords(x, y)
    np.testing.assert_allclose(s, [10, 0, -10, 10, 0, -10], atol=1e-5)
    np.testing.assert_allclose(cte, [0, 0, 0, 0.25, 0, 0], atol=1e-5)  # heading south: +x is left
    np.testing.assert_allclose(lanes.leader(s), [-10, 10, 0, -10, 10, 0], atol=1e-5)
    np.testing.assert_allclose(lanes.lane_sum(jnp.arange(6.0)), [3, 3, 3, 12, 12, 12])
    px, py = lanes.point(s, cte)
    np.testing.assert_allclose(px, x, atol=1e-5)
    np.testing.assert_allclose(py, y, atol=1e-5)


def test_hash_stream_uniforms_and_normals():
    seeds = jnp.arange(4096, dtype=jnp.uint32)
    words = hash_bits(stream_key(seeds, 7), 8)
    assert words.shape == (8, 4096) and words.dtype == jnp.uint32
    np.testing.assert_array_equal(words, hash_bits(stream_key(seeds, 7), 8))  # deterministic
    assert not np.array_equal(words, hash_bits(stream_key(seeds, 8), 8))
    for u in (*uniform_halves(words), *uniform_bytes(words)):
        u = np.asarray(u)
        assert u.min() > 0 and u.max() < 1
        assert abs(u.mean() - 0.5) < 0.01
    z = np.asarray(approx_normal(words)).ravel()
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1.0) < 0.02
    assert np.abs(z).max() <= 3.47
    # neighbouring seeds and counters are uncorrelated
    a = np.asarray(approx_normal(hash_bits(stream_key(seeds, 1), 1)))[0]
    b = np.asarray(approx_normal(hash_bits(stream_key(seeds + 1, 1), 1)))[0]
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.05
