"""The paper's two urban driving scenarios as pure, jittable JAX envs: unprotected left turn, merge.

The paper's simulator was never released; this follows its description (section "Vehicle Driving
Domain"): kinematic bicycle vehicles updated at 10 Hz, traffic driven by the intelligent driver
model with lane keeping and noise in distance keeping and actions, random initial positions and
speeds in a region and range for every vehicle, a Stanley controller steering the ego along its
track, one continuous action (the ego's acceleration), and the paper's reward (-200 crash, +200
goal, small penalties for being too close and too slow or fast, small progress incentive).
An episode return above 50 counts as solved; here that needs the goal: everything but the goal
bonus adds up to at most ``progress_reward`` (40) per episode. docs/driving.md has the details.

Layouts (right-hand traffic, lanes ``lane_width`` = w = 3.5 m wide):

* ``left_turn``: a four-way intersection of two roads with ``num_lanes`` (2) lanes per direction,
  centred on the origin. The ego approaches from the south in the inner northbound lane
  (x = +w/2) and turns left (a quarter circle of radius (num_lanes + 1/2) w) into the inner
  westbound lane (y = +w/2). Oncoming traffic (``num_traffic`` = 20 cars, 10 per lane) drives
  south in both southbound lanes straight through without yielding, each lane's cars as one
  tight platoon that is passing when the ego arrives, then one long gap: the ego must wait for
  the gap in both lanes. Goal: ``goal_distance`` (25 m) past the end of the turn. Time limit 30 s.
* ``merge``: one eastbound main lane (y = 0) of dense traffic (12 cars); the ego's on-ramp meets
  it at ``ramp_angle_deg`` (15 deg) and bends into it (an arc of ``merge_radius``, 50 m) at the
  merge point x = 0, then follows the main lane. Traffic ignores the ego until the ego's centre is
  within ``yield_offset`` (1.75 m) of the lane centre; from then on the cars behind it follow it
  (IDM). Goal: ``goal_distance`` (40 m) past the merge point. Time limit 25 s.

Traffic lives on one loop per lane: a car that drives ``ring_length`` past the loop's upstream
end re-enters there (outside sensing range), so the density stays constant and every car's leader
is a fixed index (car i follows car i - 1 of its lane; the lane's first car follows its last
around the loop); nobody overtakes, so no all-pairs search is needed. Only the ego is tested for
collision (oriented boxes) against every traffic car.

Arrays: ego and per-env fields are ``[*batch]``, per-traffic-car fields ``[M, *batch]``
(vehicle axis first). ``step``/``reset`` use ``batch = ()``; ``step_batch``/``reset_batch`` use
``batch = (B,)``, batch axis LAST (the layout decides the speed: docs/benchmarks.md), and transpose
observations and actions at the boundary. ``vmap(step)`` works too (its states are batch-first).
``take_env(state, i)`` picks env i out of a batch-last state.

Observation (float32 ``[obs_size]``, obs_size = 10 + 7 K, K = ``observed_agents`` = 6 -> 52):

====  =========================================================  =========
idx   entry                                                       scaling
====  =========================================================  =========
0     ego speed                                                   / 10 m/s
1     ego acceleration over the last step                         / 3 m/s^2
2     track progress s / goal_s (s: front-axle arc length)        fraction
3     distance along the track to the conflict zone (< 0 past)    / 50 m
4     distance along the track to the goal                        / 100 m
5-8   track curvature at s + 0, 5, 10, 20 m                       x 5 m
9     time t / max_steps                                          fraction
10+7k agent k: traffic cars within ``sensing_range`` (60 m), approaching ones (centre distance
      shrinking) nearest first, then receding ones nearest first; the first K of them:
      +0, +1 relative position, ego frame (x forward, y left)      / 60 m
      +2, +3 relative velocity (v_agent - v_ego), ego frame        / 10 m/s
      +4, +5 cos, sin of (agent heading - ego heading)
      +6     presence mask (1 present; 0 absent or out of range: the slot is all zeros)
====  =========================================================  =========

Reward per step (constants are config fields; defaults in brackets): ``progress_reward / goal_s``
[40 / goal_s] per metre of track progress; ``- close_penalty * max(0, 1 - gap / close_gap)``
[0.5, 6 m] for the closest traffic car whose centre is within ``close_lateral`` [2.5 m] of the
ego's centre line, gap = |longitudinal centre offset| - car_length;
``- slow_penalty * max(0, 1 - v / slow_speed)`` [0.2, 4 m/s];
``- fast_penalty * max(0, v - speed_limit)`` [0.1 per m/s, 12 m/s]; ``+ crash_reward`` [-200]
when the ego's box overlaps a traffic car's (ends the episode; a crash in the goal step wins);
``+ goal_reward`` [+200] when s reaches goal_s (ends the episode). The time limit truncates
(``info["truncated"]``; ``done`` is then True too).

Action: one float in [-1, 1] (clipped), the ego's acceleration: ``a * ego_max_accel`` [5 m/s^2]
for a >= 0, ``a * ego_max_brake`` [5 m/s^2] for a < 0. A NaN action is treated as 0 (coast) and
flagged in ``info["nan_action"]``; the Gymnasium wrapper raises on it instead.

Randomness: ``reset(key)`` turns the key's bits into a uint32 episode seed; every spawn draw and
the per-step traffic noise come from a counter-based hash of (seed, step, slot) (``sim.hash_bits``)
so single and batched steps agree exactly and no PRNG key is carried in the state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from scn.envs.driving.sim import (
    DT,
    Lane,
    Track,
    TrafficLanes,
    any0,
    approx_normal,
    bicycle_step,
    boxes_overlap,
    fmix32,
    hash_bits,
    idm_accel,
    materialize,
    min0,
    sin_cos,
    sin_cos_small,
    stanley_steer,
    stream_key,
    sum0,
    uniform_bytes,
    uniform_halves,
    wrap_angle,
)
from scn.errors import ScnError

SCENARIOS = ("left_turn", "merge")

SPEED_SCALE = 10.0  # m/s, observation scaling of speeds
ACCEL_SCALE = 3.0  # m/s^2
CONFLICT_SCALE = 50.0  # m
GOAL_SCALE = 100.0  # m
CURVATURE_SCALE = 5.0  # m (curvature * 5 = 1 for a 5 m radius)
LOOK_AHEAD = (0.0, 5.0, 10.0, 20.0)  # m, curvature samples ahead of the ego
EGO_FEATURES = 10
AGENT_FEATURES = 7


# ----------------------------------------------------------------------------- configs


@dataclass(frozen=True)
class DrivingConfig:
    """Parameters both scenarios share (``make_driving_env(name, **overrides)`` sets any field)."""

    time_limit_s: float = 25.0
    """episode time limit in seconds (max_steps = time_limit_s / 0.1)"""
    num_traffic: int = 10
    """traffic cars M in all (split evenly over the traffic lanes)"""
    observed_agents: int = 6
    """K nearest traffic cars in the observation"""
    sensing_range: float = 60.0
    """m; cars farther from the ego (centre to centre) are absent from the observation"""
    lane_width: float = 3.5
    """m"""
    car_length: float = 4.5
    """m, every vehicle"""
    car_width: float = 1.8
    """m"""
    wheelbase: float = 2.7
    """m; box centre half a wheelbase ahead of the rear axle"""
    max_steer: float = 0.6
    """rad, steering limit of every vehicle"""
    stanley_gain: float = 2.5
    """k in delta = heading_error + arctan(k e / (k_soft + v)), ego and traffic"""
    stanley_softening: float = 1.0
    """k_soft, m/s"""
    ego_max_accel: float = 5.0
    """m/s^2 at action +1"""
    ego_max_brake: float = 5.0
    """m/s^2 of braking at action -1 (symmetric by default: a zero-mean exploration policy then
    neither speeds up nor slows down on average)"""
    ego_max_speed: float = 15.0
    """m/s; ego speed is clamped to [0, ego_max_speed]"""
    ego_spawn_s: tuple[float, float] = (0.0, 15.0)
    """range of the ego's initial arc length on its track (m, front axle)"""
    ego_spawn_speed: tuple[float, float] = (4.0, 8.0)
    """range of the ego's initial speed (m/s)"""
    ring_start: float = -150.0
    """lane coordinate (m from the layout origin, along the traffic direction) where each
    lane's traffic loop starts; cars that pass ring_start + ring_length re-enter here"""
    ring_length: float = 280.0
    """m of lane each traffic loop covers"""
    traffic_spawn_gap: float = 10.0
    """m, least bumper-to-bumper gap between traffic cars at reset; the rest of the loop is
    shared out at random"""
    traffic_spawn_speed: tuple[float, float] = (8.0, 12.0)
    """range of traffic initial speeds (m/s)"""
    traffic_desired_speed: tuple[float, float] = (10.0, 13.0)
    """range of the per-car IDM desired speed v0 (m/s)"""
    traffic_time_gap: tuple[float, float] = (1.0, 1.6)
    """range of the per-car IDM time gap T (s)"""
    traffic_standstill_gap: tuple[float, float] = (2.0, 3.0)
    """range of the per-car IDM standstill gap s0 (m)"""
    traffic_max_accel: float = 1.5
    """IDM a_max (m/s^2)"""
    traffic_comfort_brake: float = 2.0
    """IDM comfortable deceleration b (m/s^2)"""
    traffic_max_brake: float = 8.0
    """physical braking limit of traffic (m/s^2); IDM output is clipped to it"""
    traffic_accel_noise: float = 0.2
    """std of the noise added to every traffic acceleration each step (m/s^2)"""
    traffic_gap_noise: float = 0.05
    """relative std of the noise on the gap each traffic car perceives each step"""
    traffic_lateral_jitter: float = 0.3
    """m, traffic starts up to this far off its lane centre (lane keeping pulls it back)"""
    traffic_heading_jitter: float = 0.03
    """rad, traffic starts up to this far off its lane heading"""
    goal_distance: float = 25.0
    """m along the ego's track past the turn end / merge point to the goal"""
    crash_reward: float = -200.0
    """reward of the step the ego's box overlaps a traffic car's (ends the episode)"""
    goal_reward: float = 200.0
    """reward of the step the ego reaches the goal (ends the episode)"""
    progress_reward: float = 40.0
    """reward for the whole way from track start to the goal: progress_reward / goal_s per m"""
    close_gap: float = 6.0
    """m; a traffic car within close_lateral of the ego's centre line (ego frame) whose
    bumper-to-bumper gap along the ego's heading is below this is too close"""
    close_lateral: float = 2.5
    """m, half width of the band ahead of and behind the ego where cars count as close"""
    close_penalty: float = 0.5
    """per-step penalty at zero gap (linear in the gap, 0 at close_gap)"""
    slow_speed: float = 4.0
    """m/s below which the ego is too slow"""
    slow_penalty: float = 0.2
    """per-step penalty at standstill (linear in speed, 0 at slow_speed)"""
    speed_limit: float = 12.0
    """m/s above which the ego is too fast"""
    fast_penalty: float = 0.1
    """per-step penalty per m/s above the speed limit"""


@dataclass(frozen=True)
class LeftTurnConfig(DrivingConfig):
    """Unprotected left turn across oncoming traffic (see the module docstring)."""

    time_limit_s: float = 30.0
    num_lanes: int = 2
    """lanes per direction on the north-south road (1 or 2); traffic drives in every
    southbound lane, num_traffic / num_lanes cars each"""
    ego_spawn_s: tuple[float, float] = (15.0, 30.0)
    ego_spawn_speed: tuple[float, float] = (2.0, 6.0)
    num_traffic: int = 20
    traffic_spawn_gap: float = 7.0
    traffic_time_gap: tuple[float, float] = (0.8, 1.2)
    platoon_gap_spread: float = 3.0
    """m; a lane's cars spawn as one platoon, consecutive cars traffic_spawn_gap plus
    U(0, spread) apart (bumper to bumper); the rest of the loop is one long gap"""
    gap_arrival_s: tuple[float, float] = (6.0, 12.0)
    """range of the time (s) at which each lane's platoon has passed: its last car's rear axle
    reaches the intersection's centre line if it kept its spawn speed (drawn per lane)"""
    approach_length: float = 40.0
    """m of straight northbound approach from track start to the stop line"""
    exit_length: float = 40.0
    """m of straight westbound track after the turn"""


@dataclass(frozen=True)
class MergeConfig(DrivingConfig):
    """On-ramp merge into a lane of dense traffic (see the module docstring)."""

    num_traffic: int = 12
    traffic_gap_power: float = 1.0
    """spawn-gap weights are Exp(1) ** power: 1 spreads the free road like a Poisson stream,
    larger powers bunch traffic into platoons with a few long gaps between them"""
    ring_start: float = -160.0
    ring_length: float = 300.0
    traffic_spawn_speed: tuple[float, float] = (7.0, 10.0)
    traffic_desired_speed: tuple[float, float] = (9.0, 11.0)
    ego_spawn_speed: tuple[float, float] = (3.0, 12.0)
    goal_distance: float = 40.0
    ramp_length: float = 60.0
    """m of straight ramp from track start to the merge arc"""
    ramp_angle_deg: float = 15.0
    """angle between ramp and main lane"""
    merge_radius: float = 50.0
    """m, radius of the arc that bends the ramp into the main lane"""
    exit_length: float = 60.0
    """m of main lane on the ego's track after the merge point"""
    yield_offset: float = 1.75
    """m; traffic follows the ego once the ego's centre is this close to the lane centre"""


_CONFIGS = {"left_turn": LeftTurnConfig, "merge": MergeConfig}

# fields that must be > 0 / >= 0; ranges must be (lo, hi) with lo <= hi
_POSITIVE = {"time_limit_s", "num_traffic", "observed_agents", "sensing_range", "lane_width",
             "car_length", "car_width", "wheelbase", "max_steer", "stanley_gain",
             "stanley_softening", "ego_max_accel", "ego_max_brake", "ego_max_speed", "ring_length",
             "traffic_max_accel", "traffic_comfort_brake", "traffic_max_brake", "goal_distance",
             "close_gap", "close_lateral", "slow_speed", "speed_limit", "approach_length",
             "exit_length", "ramp_length", "ramp_angle_deg", "merge_radius", "yield_offset",
             "num_lanes", "traffic_gap_power"}
_NON_NEGATIVE = {"traffic_spawn_gap", "platoon_gap_spread", "traffic_accel_noise",
                 "traffic_gap_noise", "traffic_lateral_jitter", "traffic_heading_jitter",
                 "progress_reward", "close_penalty", "slow_penalty", "fast_penalty", "goal_reward"}
_STRICT_RANGES = {"traffic_desired_speed", "traffic_time_gap"}  # lo must be > 0


def _check_value(name: str, default: Any, value: Any) -> Any:
    """The validated (and normalised) value of one config field, or a ScnError."""
    if isinstance(default, tuple):
        ok = (isinstance(value, tuple | list) and len(value) == 2
              and all(isinstance(v, int | float) and not isinstance(v, bool)
                      and np.isfinite(v) for v in value) and value[0] <= value[1])
        if not ok:
            raise ScnError(f"{name} must be a (low, high) pair of numbers with low <= high, "
                           f"got {value!r}")
        if name in _STRICT_RANGES and value[0] <= 0:
            raise ScnError(f"{name} must be positive, got {value!r}")
        if value[0] < 0:
            raise ScnError(f"{name} must be non-negative, got {value!r}")
        return (float(value[0]), float(value[1]))
    if isinstance(default, bool) or not isinstance(default, int | float):
        raise AssertionError(f"config field {name} has an unsupported type")
    if isinstance(default, int):
        if not isinstance(value, int | np.integer) or isinstance(value, bool):
            raise ScnError(f"{name} must be an integer, got {value!r}")
        value = int(value)
    else:
        if (not isinstance(value, int | float | np.floating) or isinstance(value, bool)
                or not np.isfinite(value)):
            raise ScnError(f"{name} must be a finite number, got {value!r}")
        value = float(value)
    if name in _POSITIVE and value <= 0:
        raise ScnError(f"{name} must be positive, got {value!r}")
    if name in _NON_NEGATIVE and value < 0:
        raise ScnError(f"{name} must be non-negative, got {value!r}")
    return value


def make_config(scenario: str, **overrides: Any) -> DrivingConfig:
    """The config of ``scenario`` with ``overrides``; ScnError on unknown names or bad values."""
    if scenario not in _CONFIGS:
        raise ScnError(f"unknown driving scenario {scenario!r}: accepted: {', '.join(SCENARIOS)}")
    cls = _CONFIGS[scenario]
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ScnError(f"unknown {scenario} parameter(s) {', '.join(unknown)}: accepted: "
                       f"{', '.join(names)}")
    defaults = cls()
    values = {k: _check_value(k, getattr(defaults, k), v) for k, v in overrides.items()}
    cfg = dataclasses.replace(defaults, **values)
    lanes = _num_lanes(cfg)
    if isinstance(cfg, LeftTurnConfig) and cfg.num_lanes not in (1, 2):
        raise ScnError(f"num_lanes must be 1 or 2, got {cfg.num_lanes}")
    if cfg.num_traffic % lanes:
        raise ScnError(f"num_traffic must be a multiple of the {lanes} traffic lanes, got "
                       f"{cfg.num_traffic}")
    most = cfg.traffic_spawn_gap + getattr(cfg, "platoon_gap_spread", 0.0)  # left turn: platoons
    need = cfg.num_traffic // lanes * (cfg.car_length + most)
    if need > cfg.ring_length:
        raise ScnError(f"{scenario}: {cfg.num_traffic // lanes} cars per lane with spawn gaps "
                       f"up to {most:g} m need ring_length >= {need:g} m, got "
                       f"{cfg.ring_length:g}")
    if cfg.max_steer > np.pi / 4 or cfg.traffic_heading_jitter > np.pi / 4:
        raise ScnError("max_steer and traffic_heading_jitter must be at most pi/4")
    if cfg.ego_max_speed * np.tan(cfg.max_steer) / cfg.wheelbase * DT > np.pi / 4:
        raise ScnError("ego_max_speed * tan(max_steer) / wheelbase * 0.1 s (the largest heading "
                       "change in one step) must be at most pi/4")
    if round(cfg.time_limit_s / DT) < 1:
        raise ScnError(f"time_limit_s must be at least {DT} s, got {cfg.time_limit_s}")
    if cfg.ego_spawn_s[1] >= cfg.goal_distance + _route_to_turn(cfg):
        raise ScnError(f"ego_spawn_s {cfg.ego_spawn_s} must end before the goal")
    return cfg


def _num_lanes(cfg: DrivingConfig) -> int:
    return cfg.num_lanes if isinstance(cfg, LeftTurnConfig) else 1


def _turn_radius(cfg: LeftTurnConfig) -> float:
    """From the inner northbound lane at the south edge of the intersection to the inner
    westbound lane at its west edge: a quarter circle of radius (lanes + 1/2) lane widths."""
    return (cfg.num_lanes + 0.5) * cfg.lane_width


def _route_to_turn(cfg: DrivingConfig) -> float:
    """Arc length from track start to the end of the turn / the merge point."""
    if isinstance(cfg, LeftTurnConfig):
        return cfg.approach_length + _turn_radius(cfg) * np.pi / 2
    assert isinstance(cfg, MergeConfig)
    return cfg.ramp_length + cfg.merge_radius * np.deg2rad(cfg.ramp_angle_deg)


# ----------------------------------------------------------------------------- layouts


@dataclass(frozen=True, eq=False)
class Layout:
    """Static geometry of a scenario (numpy; constants inside jit)."""

    track: Track
    """the ego's track"""
    traffic: TrafficLanes
    """the traffic lanes (traffic drives along each lane's heading) and cars per lane"""
    conflict_s: float
    """ego arc length (front axle) where its box can first overlap a car in a traffic lane"""
    conflict_end_s: float
    """left turn: where it last can; merge: from where on the ego is in the lane"""
    turn_end_s: float
    """end of the turn (left turn) / the merge point (merge)"""
    goal_s: float
    """ego arc length of the goal"""
    yield_to_ego: bool
    """traffic follows the ego once it is in the lane (merge)"""
    roads: tuple
    """((points [P, 2], width), ...) road strips, for rendering"""
    markings: tuple
    """((points [P, 2], dashed, rgb), ...) lane markings, for rendering"""
    view: tuple[float, float, float]
    """(centre x, centre y, half extent) of the rendered square, m (the camera)"""
    view_bounds: tuple[float, float, float, float]
    """(x min, x max, y min, y max) the camera may show: it follows the ego inside them"""


def _conflict_interval(track: Track, lanes: TrafficLanes,
                       cfg: DrivingConfig) -> tuple[float, float]:
    """Arc lengths where the ego's box (front axle on the track) overlaps the band a traffic
    car's box can occupy in any traffic lane (lateral jitter included)."""
    s = np.arange(0.0, track.length, 0.05, dtype=np.float32)
    fx, fy, h = (np.asarray(a) for a in track.point_at(jnp.asarray(s)))
    half_wb = 0.5 * cfg.wheelbase
    cx, cy = fx - half_wb * np.cos(h), fy - half_wb * np.sin(h)
    band = 0.5 * cfg.car_width + cfg.traffic_lateral_jitter + cfg.car_length * 0.5 * np.sin(
        cfg.traffic_heading_jitter)
    hit = np.zeros(len(s), bool)
    for lane in lanes.lanes:
        lx, ly = lane.origin
        hit |= np.asarray(boxes_overlap(cx, cy, np.sin(h), np.cos(h), lx, ly,
                                        np.sin(lane.heading), np.cos(lane.heading),
                                        (0.5 * cfg.car_length, 0.5 * cfg.car_width),
                                        (1e4, band)))
    if not hit.any():
        return float(track.length), float(track.length)
    idx = np.flatnonzero(hit)
    return float(s[idx[0]]), float(s[idx[-1]])


def _left_turn_layout(cfg: LeftTurnConfig) -> Layout:
    w, n = cfg.lane_width, cfg.num_lanes
    half = n * w  # half width of each road
    radius = _turn_radius(cfg)
    n_arc = 12  # 7.5 degree chords: 2 cm from the circle; headings interpolate the tangents
    track = Track.from_pieces((w / 2, -half - cfg.approach_length), np.pi / 2,
                              [("line", cfg.approach_length), ("arc", radius, np.pi / 2, n_arc),
                               ("line", cfg.exit_length)])
    turn_end = float(track.s[1 + n_arc])
    lanes = TrafficLanes(tuple(Lane((-(j + 0.5) * w, 0.0), -np.pi / 2) for j in range(n)),
                         cfg.num_traffic // n)
    c0, c1 = _conflict_interval(track, lanes, cfg)
    far = 400.0
    roads = ((np.array([[0.0, -far], [0.0, far]]), 2 * half),
             (np.array([[-far, 0.0], [far, 0.0]]), 2 * half))
    yellow, white = (230, 190, 40), (235, 235, 235)
    lines = [([[0.0, half], [0.0, far]], False, yellow),  # centre lines
             ([[0.0, -half], [0.0, -far]], False, yellow),
             ([[half, 0.0], [far, 0.0]], False, yellow),
             ([[-half, 0.0], [-far, 0.0]], False, yellow),
             ([[0.0, -half], [half, -half]], False, white),  # the ego's stop line
             ([[-half, 0.0], [-half, half]], False, white)]
    for j in range(1, n):  # lane dividers
        d = j * w
        for sx, sy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
            lines.append(([[sx * d, sy * half], [sx * d, sy * far]], True, white))
            lines.append(([[sx * half, sy * d], [sx * far, sy * d]], True, white))
    markings = tuple((np.array(p), dashed, col) for p, dashed, col in lines)
    return Layout(track, lanes, c0, c1, turn_end, turn_end + cfg.goal_distance, False, roads,
                  markings, (-10.0, 6.0, 45.0), (-55.0, 35.0, -39.0, 51.0))


def _merge_layout(cfg: MergeConfig) -> Layout:
    w, alpha = cfg.lane_width, np.deg2rad(cfg.ramp_angle_deg)
    n_arc = 12
    raw = Track.from_pieces((0.0, 0.0), alpha, [("line", cfg.ramp_length),
                                                ("arc", cfg.merge_radius, -alpha, n_arc),
                                                ("line", cfg.exit_length)])
    track = raw.translated(-raw.points[1 + n_arc])  # the merge point (arc end) at the origin
    merge_s = float(track.s[1 + n_arc])
    lanes = TrafficLanes((Lane((0.0, 0.0), 0.0),), cfg.num_traffic)
    c0, _ = _conflict_interval(track, lanes, cfg)
    # from where on the ego's centre stays within yield_offset of the lane centre
    s = np.arange(0.0, track.length, 0.05, dtype=np.float32)
    _, fy, h = (np.asarray(a) for a in track.point_at(jnp.asarray(s)))
    cy = fy - 0.5 * cfg.wheelbase * np.sin(h)
    outside = np.flatnonzero(np.abs(cy) >= cfg.yield_offset)
    in_lane_s = float(s[outside[-1]]) if len(outside) else 0.0
    far = 400.0
    roads = ((np.array([[-far, 0.0], [far, 0.0]]), w), (track.points[: n_arc + 2], w))
    white = (235, 235, 235)
    edge = w / 2
    markings = ((np.array([[-far, edge], [far, edge]]), False, white),
                (np.array([[-far, -edge], [track.points[1, 0], -edge]]), False, white),
                (np.array([[0.0, -edge], [far, -edge]]), False, white))
    x0, y0 = track.points[0]
    return Layout(track, lanes, c0, in_lane_s, merge_s, merge_s + cfg.goal_distance, True, roads,
                  markings, (-20.0, -4.0, 35.0),
                  (x0 - 15.0, merge_s + cfg.goal_distance + 15.0, y0 - 25.0, 35.0))


# ----------------------------------------------------------------------------- state


class DrivingState(NamedTuple):
    """Env state, arrays only: ``[*batch]`` per env and for the ego, ``[M, *batch]`` per traffic
    car (vehicle axis first); the batch axis is last in batched states. Poses are rear-axle."""

    ego_x: jax.Array
    """ego rear-axle x (m)"""
    ego_y: jax.Array
    """ego rear-axle y (m)"""
    ego_heading: jax.Array
    """rad, wrapped to [-pi, pi]"""
    ego_v: jax.Array
    """ego speed (m/s)"""
    ego_sin: jax.Array
    """sin(ego_heading), kept with the heading (every consumer needs it)"""
    ego_cos: jax.Array
    """cos(ego_heading)"""
    x: jax.Array
    """[M] traffic rear-axle x (m)"""
    y: jax.Array
    """[M] traffic rear-axle y (m)"""
    heading: jax.Array
    """[M] traffic heading (rad)"""
    v: jax.Array
    """[M] traffic speed (m/s)"""
    sin: jax.Array
    """[M] sin(heading)"""
    cos: jax.Array
    """[M] cos(heading)"""
    v0: jax.Array
    """[M] IDM desired speed"""
    time_gap: jax.Array
    """[M] IDM time gap T"""
    standstill_gap: jax.Array
    """[M] IDM standstill gap s0"""
    s: jax.Array
    """ego's track arc length (front axle projection, m)"""
    cte: jax.Array
    """ego front axle's cross-track error (m, left > 0)"""
    track_heading: jax.Array
    """track heading at the ego's projection"""
    accel: jax.Array
    """ego acceleration over the last step (m/s^2)"""
    t: jax.Array
    """int32 steps since the episode started"""
    seed: jax.Array
    """uint32 episode seed (spawn and traffic noise)"""

    @property
    def time_s(self) -> jax.Array:
        """Seconds since the episode started."""
        return self.t * DT


def take_env(state: DrivingState, i: int) -> DrivingState:
    """Env ``i`` of a batched (batch-last) state, as a single-env state."""
    return jax.tree.map(lambda a: a[..., i], state)


def _select(done: jax.Array, fresh, old):
    """``where(done, fresh, old)`` leaf by leaf, ``done`` broadcast over leading vehicle axes."""
    def sel(a, b):
        d = done.reshape((1,) * (a.ndim - done.ndim) + done.shape)
        return jnp.where(d, a, b)
    return jax.tree.map(sel, fresh, old)


def _seed_from_key(key: jax.Array) -> jax.Array:
    """A uint32 episode seed per key (typed keys ``[*batch]`` or raw uint32 ``[*batch, W]``)."""
    data = jax.random.key_data(key) if jax.dtypes.issubdtype(key.dtype,
                                                             jax.dtypes.prng_key) else key
    data = data.astype(jnp.uint32)
    h = jnp.full(data.shape[:-1], 0x3C6EF372, jnp.uint32)
    for w in range(data.shape[-1]):
        h = fmix32(h ^ fmix32(data[..., w] + np.uint32(0x9E3779B9 * (w + 1) & 0xFFFFFFFF)))
    return h


# ----------------------------------------------------------------------------- env


@dataclass(frozen=True, eq=False)
class DrivingEnv:
    """A driving scenario as a functional env (see the module docstring for the full spec)."""

    scenario: str
    config: DrivingConfig
    layout: Layout = field(repr=False)

    act_size = 1
    action_low = -1.0
    action_high = 1.0
    dt = DT

    @property
    def obs_size(self) -> int:
        return EGO_FEATURES + AGENT_FEATURES * self.config.observed_agents

    @property
    def max_steps(self) -> int:
        return round(self.config.time_limit_s / DT)

    # ------------------------------------------------------------------ public API

    def reset(self, key: jax.Array) -> tuple[DrivingState, jax.Array]:
        """A new episode from a PRNG key: ``(state, obs [obs_size])``."""
        state = self._spawn(_seed_from_key(key))
        return state, self._observe(state)

    def step(self, state: DrivingState, action: jax.Array):
        """``(state, obs, reward, done, info)`` after one 0.1 s step; ``action`` is ``[1]``."""
        state, reward, done, info = self._transition(state, jnp.asarray(action)[..., 0])
        return state, self._observe(state), reward, done, info

    def reset_batch(self, keys: jax.Array) -> tuple[DrivingState, jax.Array]:
        """``reset`` of B envs: keys ``[B]``; state batch-last; obs ``[B, obs_size]``."""
        state = self._spawn(_seed_from_key(keys))
        return state, self._observe(state).T

    def step_batch(self, state: DrivingState, actions: jax.Array):
        """``step`` of B envs (batch-last state); actions ``[B, 1]``; obs ``[B, obs_size]``,
        reward, done and every info entry ``[B]``."""
        state, reward, done, info = self._transition(state, jnp.asarray(actions)[:, 0])
        return state, self._observe(state).T, reward, done, info

    def autoreset_step(self, state: DrivingState, action: jax.Array, key: jax.Array):
        """``step``, then where done a fresh episode from ``key``: the returned state and obs are
        the new episode's first ones; reward, done and info belong to the finished step."""
        state, reward, done, info = self._transition(state, jnp.asarray(action)[..., 0])
        state = materialize(_select(done, self._spawn(_seed_from_key(key)), state))
        return state, self._observe(state), reward, done, info

    def autoreset_step_batch(self, state: DrivingState, actions: jax.Array, keys: jax.Array):
        """``autoreset_step`` of B envs: actions ``[B, 1]``, keys ``[B]``."""
        state, reward, done, info = self._transition(state, jnp.asarray(actions)[:, 0])
        state = self._reset_where_done(done, state, keys)
        return state, self._observe(state).T, reward, done, info

    def _reset_where_done(self, done: jax.Array, state: DrivingState,
                          keys: jax.Array) -> DrivingState:
        """``where(done, fresh episode from keys, state)`` for a batch ``[B]``.

        Few envs finish in any one step, so when at most B / 8 are done only those are spawned
        (gathered by ``nonzero``, scattered back); otherwise (e.g. every env timing out
        together) all are. Same result either way: a spawn is a function of its key alone.
        """
        b = done.shape[0]
        if b < 64:
            return materialize(_select(done, self._spawn(_seed_from_key(keys)), state))
        r = b // 8

        def few(state):
            idx = jnp.nonzero(done, size=r, fill_value=b)[0]  # b: an unused slot, dropped
            fresh = self._spawn(_seed_from_key(keys[jnp.minimum(idx, b - 1)]))
            return jax.tree.map(lambda a, f: a.at[..., idx].set(f, mode="drop"), state, fresh)

        def every(state):
            return _select(done, self._spawn(_seed_from_key(keys)), state)

        return jax.lax.cond(jnp.sum(done) <= r, few, every, state)

    # ------------------------------------------------------------------ internals

    def _spawn(self, seed: jax.Array) -> DrivingState:
        """Initial state from episode seeds ``[*batch]`` (no observation)."""
        cfg, lay = self.config, self.layout
        lanes, m = lay.traffic, cfg.num_traffic
        n_lanes, per_lane = len(lanes.lanes), lanes.cars_per_lane
        # counter 0: spawn; steps use t + 1. Word 0: ego arc length and speed (16 bits each);
        # word 1: the lanes' loop phases; then per car a 16-bit gap weight and 8-bit uniforms
        # (256 levels, plenty for speeds and IDM parameters) for the rest.
        words = materialize(hash_bits(materialize(stream_key(seed, 0)), 2 + 2 * m))
        (u_s, u_phase0), (u_v, u_phase1) = (materialize(u) for u in uniform_halves(words[:2]))
        u_gap = (words[2: 2 + m] & np.uint32(0xFFF)).astype(jnp.int32)  # 12-bit table index
        _, _, u_speed, u_v0 = uniform_bytes(words[2: 2 + m])
        u_T, u_s0, u_lat, u_head = uniform_bytes(words[2 + m:])
        u_speed, u_v0, u_T, u_s0, u_lat, u_head = materialize(
            (u_speed, u_v0, u_T, u_s0, u_lat, u_head))
        u_phase = jnp.stack([u_phase0, u_phase1][:n_lanes])  # one per lane (at most 2)

        def rng(u, bounds):
            return bounds[0] + u * (bounds[1] - bounds[0])

        # ego: front axle on the track at a random arc length, heading along the track
        s = rng(u_s, cfg.ego_spawn_s)
        fx, fy, h = materialize(lay.track.point_at(s))
        sn, cs = materialize(sin_cos(h))
        # traffic, lane by lane: random gaps (at least traffic_spawn_gap, the rest of the loop
        # split by Exp(1) ** power weights) around the loop, at a random phase; car i follows
        # car i - 1. (Materialised at each cross-car step: fused, every car would redo the
        # others' logs.)
        speed = materialize(rng(u_speed, cfg.traffic_spawn_speed))
        if isinstance(cfg, LeftTurnConfig):
            # one platoon per lane: tight gaps, the rest of the loop one long gap behind it
            gaps = materialize((cfg.car_length + cfg.traffic_spawn_gap) + cfg.platoon_gap_spread
                               * ((u_gap.astype(jnp.float32) + 0.5) / 4096.0))
        else:
            weights = materialize(jnp.asarray(self._gap_weight_table)[u_gap])
            free = cfg.ring_length - per_lane * (cfg.car_length + cfg.traffic_spawn_gap)
            gaps = materialize((cfg.car_length + cfg.traffic_spawn_gap)
                               + (free / lanes.lane_sum(weights)) * weights)
        behind, heads = [], []
        for lane in range(n_lanes):  # distance of each car behind its lane's first car
            run = jnp.zeros_like(s)
            for i in range(per_lane):
                behind.append(run)
                if i + 1 < per_lane:
                    run = run + gaps[lane * per_lane + i + 1]
            if isinstance(cfg, LeftTurnConfig):
                # the last car (run behind the first) clears the centre line (lane coordinate
                # 0) after gap_arrival_s at its spawn speed; the first car is run ahead of it
                t_clear = rng(u_phase[lane], cfg.gap_arrival_s)
                heads.append(run - speed[(lane + 1) * per_lane - 1] * t_clear)
            else:
                heads.append(cfg.ring_start + u_phase[lane] * cfg.ring_length)
        phase = jnp.repeat(jnp.stack(heads), per_lane, axis=0) - cfg.ring_start
        pos = materialize(cfg.ring_start + jnp.mod(phase - jnp.stack(behind), cfg.ring_length))
        lat = cfg.traffic_lateral_jitter * (2.0 * u_lat - 1.0)
        tx, ty = lanes.point(pos, lat)
        jitter = materialize(cfg.traffic_heading_jitter * (2.0 * u_head - 1.0))
        # heading = lane heading + jitter; sin/cos by the angle-addition formulas
        j_sn, j_cs = sin_cos_small(jitter)
        ux, uy = lanes.direction(s.ndim)  # (cos, sin) of the lane heading
        zero = jnp.zeros(seed.shape, jnp.float32)
        return materialize(DrivingState(
            ego_x=fx - cfg.wheelbase * cs, ego_y=fy - cfg.wheelbase * sn, ego_heading=h,
            ego_v=rng(u_v, cfg.ego_spawn_speed), ego_sin=sn, ego_cos=cs, x=tx, y=ty,
            heading=wrap_angle(lanes.headings(s.ndim) + jitter),
            v=speed, sin=uy * j_cs + ux * j_sn,
            cos=ux * j_cs - uy * j_sn, v0=rng(u_v0, cfg.traffic_desired_speed),
            time_gap=rng(u_T, cfg.traffic_time_gap),
            standstill_gap=rng(u_s0, cfg.traffic_standstill_gap),
            s=s, cte=zero, track_heading=h, accel=zero, t=jnp.zeros(seed.shape, jnp.int32),
            seed=seed))

    @property
    def _gap_weight_table(self) -> np.ndarray:
        """Exp(1) ** traffic_gap_power at the 4096 midpoint quantiles: spawn-gap weights by
        table lookup (a log and a power per car and step, under auto-reset, cost more)."""
        u = (np.arange(4096) + 0.5) / 4096
        return (-np.log(u)) ** getattr(self.config, "traffic_gap_power", 1.0)

    def _lane_s(self, st: DrivingState) -> jax.Array:
        """``[M, *batch]`` lane coordinate of every traffic car's rear axle."""
        return materialize(self.layout.traffic.coords(st.x, st.y)[0])

    def _traffic_accel(self, st: DrivingState, ego_sn, ego_cs) -> jax.Array:
        """IDM acceleration ``[M, *batch]`` of every traffic car, with noise."""
        cfg, lay = self.config, self.layout
        lanes, m = lay.traffic, cfg.num_traffic
        s_rear = self._lane_s(st)
        # leader of car i is car i - 1 of its lane (the first follows the last around the loop)
        ahead = lanes.leader(s_rear) - s_rear  # in (-ring_length, ring_length): wrap once
        gap = jnp.where(ahead < 0, ahead + cfg.ring_length, ahead) - cfg.car_length
        v_lead = lanes.leader(st.v)
        if lay.yield_to_ego:
            half_wb = 0.5 * cfg.wheelbase
            e_s, e_off = lanes.coords_of(st.ego_x + half_wb * ego_cs, st.ego_y + half_wb * ego_sn)
            ego_ahead = e_s - half_wb - s_rear  # ego centre vs car centre, along the car's lane
            ux, uy = lanes.direction(ego_cs.ndim)
            e_v = st.ego_v[None] * (ego_cs[None] * ux + ego_sn[None] * uy)  # along the lane
            follows_ego = ((jnp.abs(e_off) < cfg.yield_offset) & (ego_ahead > 0)
                           & (ego_ahead - cfg.car_length < gap))
            gap = jnp.where(follows_ego, ego_ahead - cfg.car_length, gap)
            v_lead = jnp.where(follows_ego, e_v, v_lead)
        gap, v_lead = materialize((gap, v_lead))
        words = hash_bits(materialize(stream_key(st.seed, st.t + 1)), 2 * m)
        noise = materialize(approx_normal(words))  # [2M, *batch]
        perceived = gap * (1.0 + cfg.traffic_gap_noise * noise[:m])
        a = idm_accel(st.v, st.v0, perceived, st.v - v_lead, st.time_gap, st.standstill_gap,
                      cfg.traffic_max_accel, cfg.traffic_comfort_brake)
        a = a + cfg.traffic_accel_noise * noise[m:]
        return materialize(jnp.clip(a, -cfg.traffic_max_brake, cfg.traffic_max_accel + 1.0))

    def _transition(self, st: DrivingState, action: jax.Array):
        """One step without the observation: ``(state, reward, done, info)``."""
        cfg, lay = self.config, self.layout
        wb, lanes = cfg.wheelbase, lay.traffic
        nan_action = jnp.isnan(action)
        a = jnp.clip(jnp.where(nan_action, 0.0, action), -1.0, 1.0).astype(jnp.float32)
        ego_accel = jnp.where(a >= 0, a * cfg.ego_max_accel, a * cfg.ego_max_brake)
        e_sn, e_cs, t_sn, t_cs = st.ego_sin, st.ego_cos, st.sin, st.cos
        t_accel = self._traffic_accel(st, e_sn, e_cs)
        # ego: Stanley on its track (front-axle projection kept from the last step)
        ego_steer = materialize(stanley_steer(
            wrap_angle(st.track_heading - st.ego_heading), st.cte, st.ego_v, cfg.stanley_gain,
            cfg.stanley_softening, cfg.max_steer))
        ex, ey, eh, e_sn, e_cs, ev = materialize(bicycle_step(
            st.ego_x, st.ego_y, st.ego_heading, e_sn, e_cs, st.ego_v, ego_accel, ego_steer, wb,
            cfg.ego_max_speed))
        # traffic: IDM along the loop, Stanley on its (straight) lane from the front axle
        nd = st.s.ndim
        _, t_cte = lanes.coords(st.x + wb * t_cs, st.y + wb * t_sn)
        t_steer = materialize(stanley_steer(wrap_angle(lanes.headings(nd) - st.heading), t_cte,
                                            st.v, cfg.stanley_gain, cfg.stanley_softening,
                                            cfg.max_steer))
        x, y, heading, t_sn, t_cs, v = bicycle_step(st.x, st.y, st.heading, t_sn, t_cs, st.v,
                                                    t_accel, t_steer, wb, cfg.ego_max_speed)
        # loop: a car that was past the downstream end re-enters at the upstream end (decided on
        # the step's start position, at most one step late, far outside sensing range)
        wrapped = jnp.where(self._lane_s(st) >= cfg.ring_start + cfg.ring_length,
                            cfg.ring_length, 0.0)
        ux, uy = lanes.direction(nd)
        x, y, heading, t_sn, t_cs, v = materialize((x - wrapped * ux, y - wrapped * uy, heading,
                                                    t_sn, t_cs, v))
        # ego projection (front axle) for progress, goal and the next steering command
        s, cte, track_heading, _ = materialize(lay.track.project(ex + wb * e_cs, ey + wb * e_sn))
        # collisions: ego box against every traffic box (centres half a wheelbase ahead)
        half_wb = 0.5 * wb
        ecx, ecy = ex + half_wb * e_cs, ey + half_wb * e_sn
        dx, dy = materialize((x + half_wb * t_cs - ecx[None], y + half_wb * t_sn - ecy[None]))
        half = (0.5 * cfg.car_length, 0.5 * cfg.car_width)
        crash = materialize(any0(boxes_overlap(0.0, 0.0, e_sn[None], e_cs[None], dx, dy, t_sn,
                                               t_cs, half)))
        # too close: a car in the band along the ego's heading, bumper gap below close_gap
        fwd = dx * e_cs[None] + dy * e_sn[None]
        lat = dy * e_cs[None] - dx * e_sn[None]
        bumper = jnp.where(jnp.abs(lat) < cfg.close_lateral,
                           jnp.maximum(jnp.abs(fwd) - cfg.car_length, 0.0), np.inf)
        closeness = jnp.maximum(0.0, 1.0 - min0(bumper) / cfg.close_gap)
        goal = (s >= lay.goal_s) & ~crash
        t = st.t + 1
        truncated = (t >= self.max_steps) & ~crash & ~goal
        reward = (cfg.progress_reward / lay.goal_s * (s - st.s)
                  - cfg.close_penalty * closeness
                  - cfg.slow_penalty * jnp.maximum(0.0, 1.0 - ev / cfg.slow_speed)
                  - cfg.fast_penalty * jnp.maximum(0.0, ev - cfg.speed_limit)
                  + jnp.where(crash, cfg.crash_reward, 0.0) + jnp.where(goal, cfg.goal_reward, 0.0))
        new = DrivingState(ex, ey, eh, ev, e_sn, e_cs, x, y, heading, v, t_sn, t_cs, st.v0,
                           st.time_gap, st.standstill_gap, s, cte, track_heading,
                           (ev - st.ego_v) / DT, t, st.seed)
        info = {"crash": crash, "goal": goal, "truncated": truncated, "progress": s,
                "nan_action": nan_action}
        return new, reward.astype(jnp.float32), crash | goal | truncated, info

    def _observe(self, st: DrivingState) -> jax.Array:
        """``[obs_size, *batch]`` observation (layout in the module docstring)."""
        cfg, lay = self.config, self.layout
        half_wb = 0.5 * cfg.wheelbase
        es, ec, sn, cs = st.ego_sin, st.ego_cos, st.sin, st.cos
        ecx, ecy = st.ego_x + half_wb * ec, st.ego_y + half_wb * es
        rx, ry = st.x + half_wb * cs - ecx[None], st.y + half_wb * sn - ecy[None]
        rng = np.float32(cfg.sensing_range)
        d2 = rx * rx + ry * ry
        m = cfg.num_traffic
        idx = np.arange(m, dtype=np.float32).reshape((m,) + (1,) * st.s.ndim)
        present = d2 <= rng * rng
        # receding cars (centre distance growing) rank after every approaching one
        rvx, rvy = st.v * cs - (st.ego_v * ec)[None], st.v * sn - (st.ego_v * es)[None]
        receding = (rx * rvx + ry * rvy > 0).astype(jnp.float32)
        # sort keys, all distinct: squared distance (+ 2 range^2 if receding; equal ones split by
        # a relative 2^-20 per index, 8x float32's resolution), out of range last
        key = materialize(jnp.where(
            present, (d2 + 1e-6 + receding * 2.0 * rng * rng) * (1.0 + idx * 2.0 ** -20),
            1e30 * (1.0 + idx)))
        # rank of every car by its key: M^2 compares; slot k then takes the car of rank k.
        # No sort, no argmin passes (slow reductions on XLA:CPU).
        rank = materialize(sum0([(key[j][None] < key).astype(jnp.int32)
                                 for j in range(m)]))  # [M, *batch]: cars nearer than each
        k_slots = min(cfg.observed_agents, m)
        slots = jnp.arange(k_slots).reshape((-1,) + (1,) * st.s.ndim)
        car = materialize(sum0([jnp.where(rank[i] == slots, i, 0) for i in range(m)]))

        # gather the slots' cars' raw state, then features on [K, *batch] arrays
        def gather(a):  # car is in [0, M): no bounds handling
            return jnp.take_along_axis(a, car, axis=0, mode="promise_in_bounds",
                                       wrap_negative_indices=False)

        gx, gy, gv, gs, gc, gkey = (gather(a) for a in (st.x, st.y, st.v, sn, cs, key))
        rx = gx + half_wb * gc - ecx[None]
        ry = gy + half_wb * gs - ecy[None]
        dvx, dvy = gv * gc - (st.ego_v * ec)[None], gv * gs - (st.ego_v * es)[None]
        ec, es = ec[None], es[None]
        present = gkey < 1e29
        feats = [(rx * ec + ry * es) / rng, (ry * ec - rx * es) / rng,
                 (dvx * ec + dvy * es) / SPEED_SCALE, (dvy * ec - dvx * es) / SPEED_SCALE,
                 gc * ec + gs * es, gs * ec - gc * es]
        agents = jnp.stack([jnp.where(present, f, 0.0) for f in feats]
                           + [present.astype(jnp.float32)], axis=1)  # [K, 7, *batch]
        agents = agents.reshape((-1, *st.s.shape))
        if k_slots < cfg.observed_agents:  # fewer cars than slots: absent
            pad = (cfg.observed_agents - k_slots) * AGENT_FEATURES
            agents = jnp.concatenate([agents, jnp.zeros((pad, *st.s.shape), jnp.float32)])
        ego = [st.ego_v / SPEED_SCALE, st.accel / ACCEL_SCALE, st.s / lay.goal_s,
               (lay.conflict_s - st.s) / CONFLICT_SCALE, (lay.goal_s - st.s) / GOAL_SCALE]
        ego += [lay.track.curvature_at(st.s + d) * CURVATURE_SCALE for d in LOOK_AHEAD]
        ego.append(st.t.astype(jnp.float32) / self.max_steps)
        return jnp.concatenate([jnp.stack(ego), agents]).astype(jnp.float32)


def make_driving_env(scenario: str, **overrides: Any) -> DrivingEnv:
    """The functional env of ``scenario`` (one of SCENARIOS) with config ``overrides``."""
    cfg = make_config(scenario, **overrides)
    layout = _left_turn_layout(cfg) if scenario == "left_turn" else _merge_layout(cfg)
    return DrivingEnv(scenario, cfg, layout)
