"""Vehicle simulation primitives for the driving scenarios: pure ``jax.numpy`` on any shape.

Everything here is elementwise over arrays whose leading axis (where there is one) is the vehicle
axis and whose trailing axes are batch axes: the scenarios call it on ``[M]`` arrays for one env
and on ``[M, B]`` arrays (batch axis last) for ``B`` envs, so one code path serves ``step``,
``vmap(step)`` and ``step_batch``.

* Kinematic bicycle (as in Thrun et al. 2006, "Stanley: the robot that won the DARPA Grand
  Challenge", which the paper cites), reference point at the rear axle.
* Tracks: polylines with cumulative arc length; projection of a point gives arc length, signed
  cross-track error, track heading and curvature there. Straight traffic lanes.
* Stanley steering (Thrun et al. 2006).
* Intelligent Driver Model (Treiber, Hennecke, Helbing 2000).
* Oriented-box collision by the separating axis test.
* A counter-based hash random stream (MurmurHash3's 32-bit finaliser, SplitMix-style counters).

Speed notes (measured on the 2-core development machine): on XLA:CPU ``jnp.sin``/``cos`` cost
~6 ns per element, ``tan`` ~16 ns and ``atan2`` ~34 ns, against ~0.5 ns for a multiply-add;
``sin_cos`` and ``arctan`` below are polynomial versions accurate to ~1.5e-7 that run 4x faster.
``jax.random`` (threefry, ~40 ns per 32-bit word when vmapped over per-env keys) is replaced for
spawning and per-step noise by ``hash_bits`` (~1.6 ns per word). ``materialize`` and the unrolled
reductions (``sum0``...) work around XLA:CPU fusion behaviour; see their docstrings.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

DT = 0.1  # s; the paper's simulator updates at 10 Hz

# pi/2 in three floats for the range reduction (Cephes' sinf split, doubled): the first two have
# few significant bits, so k times them is exact for |k| < 2^13 with or without fused multiply-add
_PIO2_A = np.float32(1.5703125)
_PIO2_B = np.float32(4.837512969970703125e-4)
_PIO2_C = np.float32(7.54978995489188216e-8)
_TWO_PI = np.float32(2 * np.pi)


# ----------------------------------------------------------------------------- XLA:CPU helpers


def materialize(tree):
    """Have XLA compute every leaf of ``tree`` once, into a buffer (values unchanged).

    XLA:CPU has no multi-output loop fusion and duplicates chains of cheap elementwise ops (a
    polynomial sin/cos, a hash, a projection pass) into every consumer fusion instead of storing
    them: a chain feeding 40 consumers is computed 40 times (measured: steps 4x slower). A
    division is an "expensive" op that XLA never duplicates; dividing by a 1 it cannot
    constant-fold (1.0 unless the value is NaN, 2.0 for NaN; for integers 1 + (x >>> 31 >> 1))
    ends each chain with one. ``jax.lax.optimization_barrier`` does not reach XLA:CPU's fusion.
    """
    def mat(a):
        a = jnp.asarray(a)
        if jnp.issubdtype(a.dtype, jnp.floating):
            return a / jnp.where(jnp.isnan(a), 2.0, 1.0).astype(a.dtype)
        if a.dtype == jnp.bool_:
            return mat(a.astype(jnp.uint8)).astype(jnp.bool_)
        if jnp.issubdtype(a.dtype, jnp.integer):
            one = 1 + (jax.lax.shift_right_logical(a, jnp.array(a.dtype.itemsize * 8 - 1, a.dtype))
                       >> 1)
            return jax.lax.div(a, one)
        return a
    return jax.tree.map(mat, tree)


def sum0(a) -> jnp.ndarray:
    """Sum over the leading axis (or of a list) as unrolled elementwise adds.

    XLA:CPU hands ``jnp.sum`` over a leading axis to a library reduction that needs its input
    materialised (a ``[K, M, ...]`` temporary for a where-sum); unrolled adds of slices fuse into
    the producer's loop instead. For the small vehicle / segment axes used here.
    """
    parts = list(a) if isinstance(a, list | tuple) else [a[i] for i in range(a.shape[0])]
    total = parts[0]
    for p in parts[1:]:
        total = total + p
    return total


def min0(a) -> jnp.ndarray:
    """Minimum over the leading axis as unrolled elementwise ops (see ``sum0``)."""
    total = a[0]
    for i in range(1, a.shape[0]):
        total = jnp.minimum(total, a[i])
    return total


def any0(a) -> jnp.ndarray:
    """Any over the leading axis as unrolled elementwise ops (see ``sum0``)."""
    total = a[0]
    for i in range(1, a.shape[0]):
        total = total | a[i]
    return total


# ----------------------------------------------------------------------------- fast math


def _sin_poly(r):
    r2 = r * r
    return r * (1 + r2 * (-1 / 6 + r2 * (1 / 120 + r2 * (-1 / 5040 + r2 * (1 / 362880)))))


def _cos_poly(r):
    r2 = r * r
    return 1 + r2 * (-0.5 + r2 * (1 / 24 + r2 * (-1 / 720 + r2 * (1 / 40320
                                                                  + r2 * (-1 / 3628800)))))


def sin_cos(x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(sin x, cos x)`` to ~1e-7 absolute for ``|x| < 1e3``: quadrant reduction + Taylor series.

    The reduced argument lies in [-pi/4, pi/4], where the series (to x^9 / x^10) are exact to
    float32 precision.
    """
    k = jnp.round(x * np.float32(2 / np.pi))
    r = ((x - k * _PIO2_A) - k * _PIO2_B) - k * _PIO2_C
    s, c = _sin_poly(r), _cos_poly(r)
    q = k.astype(jnp.int32) & 3
    sin = jnp.where(q == 0, s, jnp.where(q == 1, c, jnp.where(q == 2, -s, -c)))
    cos = jnp.where(q == 0, c, jnp.where(q == 1, -s, jnp.where(q == 2, -c, s)))
    return sin, cos


def sin_cos_small(x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(sin x, cos x)`` for ``|x| <= pi/4`` (steering angles, heading jitter): the series of
    ``sin_cos`` without its range reduction."""
    return _sin_poly(x), _cos_poly(x)


def tan(x: jnp.ndarray) -> jnp.ndarray:
    """``tan x`` for ``|x| <= pi/4`` (steering angles; ``max_steer`` is validated to that)."""
    s, c = sin_cos_small(x)
    return s / c


def arctan(z: jnp.ndarray) -> jnp.ndarray:
    """``arctan z`` to ~1.5e-7: reduction to |w| <= tan(pi/8), then Cephes' atanf polynomial."""
    a = jnp.abs(z)
    big = a > np.float32(2.414213562373095)  # tan(3 pi / 8): atan(a) = pi/2 + atan(-1/a)
    mid = a > np.float32(0.4142135623730951)  # tan(pi / 8): atan(a) = pi/4 + atan((a-1)/(a+1))
    w = (jnp.where(big, -1.0, jnp.where(mid, a - 1, a))
         / jnp.where(big, a, jnp.where(mid, a + 1, 1.0)))
    w2 = w * w
    p = w + w * w2 * (-3.33329491539e-1 + w2 * (1.99777106478e-1
                                                + w2 * (-1.38776856032e-1 + w2 * 8.05374449538e-2)))
    off = jnp.where(big, np.float32(np.pi / 2), jnp.where(mid, np.float32(np.pi / 4), 0.0))
    return jnp.where(z < 0, -(off + p), off + p)


def wrap_angle(x: jnp.ndarray) -> jnp.ndarray:
    """Angle wrapped to [-pi, pi]."""
    return x - _TWO_PI * jnp.round(x / _TWO_PI)


# ----------------------------------------------------------------------------- random stream

_GOLDEN = np.uint32(0x9E3779B9)


def fmix32(h: jnp.ndarray) -> jnp.ndarray:
    """MurmurHash3's 32-bit finaliser: a bijective avalanche mix of uint32 words."""
    h = h ^ (h >> 16)
    h = h * np.uint32(0x85EBCA6B)
    h = h ^ (h >> 13)
    h = h * np.uint32(0xC2B2AE35)
    return h ^ (h >> 16)


def stream_key(seed: jnp.ndarray, counter: jnp.ndarray | int) -> jnp.ndarray:
    """A per-(env, counter) uint32 key: ``seed`` is the env's episode seed, ``counter`` e.g. the
    step. Two mixes, so that nearby seeds and counters give unrelated keys."""
    return fmix32(seed ^ fmix32(jnp.asarray(counter).astype(jnp.uint32) + _GOLDEN))


def hash_bits(key: jnp.ndarray, n: int) -> jnp.ndarray:
    """``[n, *key.shape]`` uint32 words from a ``stream_key`` (SplitMix-style: mix(key + i phi))."""
    i = jnp.arange(1, n + 1, dtype=jnp.uint32).reshape((n,) + (1,) * jnp.ndim(key))
    return fmix32(key[None] + i * _GOLDEN)


def uniform_halves(words: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Two uniforms in (0, 1) (16 bits each) from every uint32 word."""
    lo = (words & np.uint32(0xFFFF)).astype(jnp.float32)
    hi = (words >> 16).astype(jnp.float32)
    scale, half = np.float32(1 / 65536), np.float32(0.5 / 65536)
    return lo * scale + half, hi * scale + half


def uniform_bytes(words: jnp.ndarray) -> tuple[jnp.ndarray, ...]:
    """Four uniforms in (0, 1) (8 bits each: 256 levels) from every uint32 word."""
    scale, half = np.float32(1 / 256), np.float32(0.5 / 256)
    return tuple(((words >> (8 * i)) & np.uint32(0xFF)).astype(jnp.float32) * scale + half
                 for i in range(4))


def approx_normal(words: jnp.ndarray) -> jnp.ndarray:
    """Approximately standard-normal draws, one per uint32 word: the Irwin-Hall sum of its four
    bytes as uniforms, centred and scaled to unit variance (bounded at +-3.45, 1021 levels; no
    transcendental, a quarter of the hash work of four 16-bit uniforms)."""
    words = words.astype(jnp.int32)  # bytes are the same; int32 sums convert faster
    total = ((words & 0xFF) + ((words >> 8) & 0xFF) + ((words >> 16) & 0xFF)
             + ((words >> 24) & 0xFF)).astype(jnp.float32)
    # each byte b: uniform (b + 0.5) / 256 with mean 1/2, variance (1 - 1/256^2) / 12
    return (total * np.float32(1 / 256) + np.float32(2 / 256) - 2.0) * np.float32(
        np.sqrt(3.0 / (1 - 1 / 65536)))


# ----------------------------------------------------------------------------- vehicles


def bicycle_step(x, y, heading, sin, cos, v, accel, steer, wheelbase: float, v_max: float,
                 dt: float = DT):
    """One step of the kinematic bicycle model about the rear axle.

    ``x' = v cos(heading)``, ``y' = v sin(heading)``, ``heading' = v tan(steer) / wheelbase``,
    ``v' = accel``, with the speed clamped to ``[0, v_max]`` (no reversing). Integration: the speed
    is updated first and the move uses the step's mean speed (exact for constant acceleration on a
    straight line, so stopping distances are right); the heading is updated before the position
    (semi-implicit Euler, whose circles close for small ``dt``).

    ``sin``/``cos`` are those of ``heading``, carried along with it: they are advanced by the
    exact rotation of the step's heading change (|change| <= pi/4, which the env's config
    validation guarantees) and renormalised, which costs less than half of a fresh ``sin_cos``;
    they stay within ~1e-5 of ``sin_cos(heading)`` over an episode (~1e-4 after 20,000 steps of
    hard turning).

    Returns ``(x, y, heading, sin, cos, v)`` after the step.
    """
    v_new, tan_steer = materialize((jnp.clip(v + accel * dt, 0.0, v_max), tan(steer)))
    v_mean = 0.5 * (v + v_new)
    turn = materialize(v_mean * tan_steer / wheelbase * dt)
    st, ct = sin_cos_small(turn)
    s_raw, c_raw = sin * ct + cos * st, cos * ct - sin * st
    # renormalise: 1/sqrt(n2) for n2 = 1 + eps (eps ~ 1e-7) is 1.5 - n2/2 to O(eps^2)
    norm = 1.5 - 0.5 * (s_raw * s_raw + c_raw * c_raw)
    s, c = materialize((s_raw * norm, c_raw * norm))
    return (x + v_mean * c * dt, y + v_mean * s * dt, wrap_angle(heading + turn), s, c, v_new)


def stanley_steer(heading_error, cte_left, v, gain: float, softening: float, max_steer: float):
    """Stanley steering angle (Thrun et al. 2006): ``heading_error + arctan(k e / (k_soft + v))``.

    ``e`` in that formula is the front axle's cross-track error measured positive to the RIGHT of
    the track (so the correction steers left); our projections give ``cte_left`` (positive to the
    left), hence the minus sign. ``heading_error`` = track heading - vehicle heading (wrapped).
    Clipped to ``+-max_steer``.
    """
    delta = heading_error + arctan(-gain * cte_left / (softening + v))
    return jnp.clip(delta, -max_steer, max_steer)


def idm_accel(v, v0, gap, dv, time_gap, s0, a_max: float, b_comf: float, delta: float = 4.0):
    """Intelligent Driver Model acceleration (Treiber, Hennecke, Helbing 2000).

    ``a = a_max [1 - (v/v0)^delta - (s*/s)^2]``, ``s* = s0 + v T + v dv / (2 sqrt(a_max b))``,
    with ``gap`` = s (net bumper-to-bumper distance to the leader, floored at 0.1 m) and ``dv`` =
    v - v_leader (approach rate). ``s*`` is floored at ``s0`` as in Treiber's later formulation
    (a faster leader does not pull the follower closer than the standstill gap).
    """
    s_star = s0 + jnp.maximum(v * time_gap + v * dv / (2.0 * np.sqrt(a_max * b_comf)), 0.0)
    ratio = v / v0
    free = ratio ** 4 if delta == 4.0 else ratio ** delta
    inter = s_star / jnp.maximum(gap, 0.1)
    return a_max * (1.0 - free - inter * inter)


def boxes_overlap(ax, ay, a_sin, a_cos, bx, by, b_sin, b_cos, a_half: tuple[float, float],
                  b_half: tuple[float, float] | None = None):
    """Whether oriented boxes overlap (separating axis test on the 4 edge normals).

    Boxes are given by centre and sin/cos of heading; ``a_half`` / ``b_half`` are (half length,
    half width), ``b_half`` defaults to ``a_half``. Touching boxes do not overlap (strict test).
    Any shapes that broadcast.
    """
    al, aw = a_half
    bl, bw = a_half if b_half is None else b_half
    dx, dy = bx - ax, by - ay
    c = jnp.abs(a_cos * b_cos + a_sin * b_sin)  # |cos(b - a)|
    s = jnp.abs(a_cos * b_sin - a_sin * b_cos)  # |sin(b - a)|
    # on each axis: |centre distance| >= sum of the two boxes' projected half extents -> separated
    sep_a1 = jnp.abs(dx * a_cos + dy * a_sin) >= al + bl * c + bw * s
    sep_a2 = jnp.abs(dy * a_cos - dx * a_sin) >= aw + bl * s + bw * c
    sep_b1 = jnp.abs(dx * b_cos + dy * b_sin) >= bl + al * c + aw * s
    sep_b2 = jnp.abs(dy * b_cos - dx * b_sin) >= bw + al * s + aw * c
    return ~(sep_a1 | sep_a2 | sep_b1 | sep_b2)


def box_corners(cx, cy, heading, half_length: float, half_width: float) -> np.ndarray:
    """``[..., 4, 2]`` corners of oriented boxes (numpy; for rendering and tests)."""
    cx, cy, heading = np.asarray(cx), np.asarray(cy), np.asarray(heading)
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    lx = np.array([1, 1, -1, -1]) * half_length
    ly = np.array([1, -1, -1, 1]) * half_width
    return np.stack([cx[..., None] + lx * c - ly * s, cy[..., None] + lx * s + ly * c], axis=-1)


# ----------------------------------------------------------------------------- tracks


@dataclass(frozen=True, eq=False)
class Track:
    """A polyline with cumulative arc length, per-vertex tangent headings and per-segment curvature.

    Arrays are numpy constants (they become XLA constants inside jit). Between vertices the heading
    is interpolated linearly in arc length, so a finely sampled arc gives a smooth heading for
    Stanley; the curvature of segment i is its heading change over its length.
    """

    points: np.ndarray  # [S+1, 2] vertices
    headings: np.ndarray  # [S+1] tangent heading at each vertex (unwrapped)
    s: np.ndarray  # [S+1] cumulative arc length at each vertex

    @staticmethod
    def from_points(points, headings=None) -> Track:
        """A track through ``points`` ([S+1, 2]); vertex headings default to the mean direction of
        the adjacent segments."""
        p = np.asarray(points, np.float64)
        seg = np.diff(p, axis=0)
        seg_h = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        if headings is None:
            inner = 0.5 * (seg_h[:-1] + seg_h[1:])
            headings = np.concatenate([seg_h[:1], inner, seg_h[-1:]])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
        return Track(p, np.unwrap(np.asarray(headings, np.float64)), s)

    @staticmethod
    def from_pieces(start, heading: float, pieces) -> Track:
        """Turtle-style construction from a start pose: ``("line", length)`` and
        ``("arc", radius, angle, n)`` pieces (``angle`` > 0 turns left; ``n`` chords)."""
        pts, hs = [np.asarray(start, np.float64)], [float(heading)]
        for piece in pieces:
            p, h = pts[-1], hs[-1]
            if piece[0] == "line":
                pts.append(p + piece[1] * np.array([np.cos(h), np.sin(h)]))
                hs.append(h)
            elif piece[0] == "arc":
                _, radius, angle, n = piece
                side = np.sign(angle)
                centre = p + side * radius * np.array([-np.sin(h), np.cos(h)])
                for k in range(1, n + 1):
                    hk = h + angle * k / n
                    pts.append(centre + side * radius * np.array([np.sin(hk), -np.cos(hk)]))
                    hs.append(hk)
            else:
                raise ValueError(f"unknown track piece {piece[0]!r}")
        return Track.from_points(np.stack(pts), hs)

    def translated(self, offset) -> Track:
        return Track(self.points + np.asarray(offset, np.float64), self.headings, self.s)

    # derived per-segment constants (float32)
    @property
    def length(self) -> float:
        return float(self.s[-1])

    @cached_property
    def _seg(self):
        p = self.points
        d = np.diff(p, axis=0)
        ln = np.hypot(d[:, 0], d[:, 1])
        dh = np.diff(self.headings)
        f = np.float32
        return (p[:-1, 0].astype(f), p[:-1, 1].astype(f), (d[:, 0] / ln).astype(f),
                (d[:, 1] / ln).astype(f), ln.astype(f), self.s[:-1].astype(f),
                self.headings[:-1].astype(f), (dh / ln).astype(f))

    def curvatures(self) -> np.ndarray:
        """``[S]`` curvature of each segment (1/m, > 0 turning left)."""
        return self._seg[7]

    def project(self, px, py):
        """Project points (any shape) onto the track.

        Returns ``(s, cte, heading, curvature)``: arc length of the closest point, signed distance
        to it (positive LEFT of the track), the track heading there (interpolated between vertex
        tangents, wrapped) and the curvature of that segment.

        One unrolled pass over the S segments keeps the index of the closest (elementwise ops
        only; XLA:CPU's argmin over a leading axis is a slow reduction), then the outputs are
        recomputed on that segment from gathered constants, so that only the index has to be
        carried through the pass.
        """
        ax, ay, ux, uy, ln = self._seg[:5]
        best_d2, best_k = None, None
        for i in range(len(ax)):
            rx, ry = px - ax[i], py - ay[i]
            along_raw = rx * ux[i] + ry * uy[i]
            cross = ux[i] * ry - uy[i] * rx
            over = jnp.maximum(jnp.maximum(-along_raw, along_raw - ln[i]), 0.0)  # beyond the ends
            d2 = over * over + cross * cross
            if best_d2 is None:
                best_d2, best_k = d2, jnp.zeros(jnp.shape(d2), jnp.int32)
            else:
                closer = d2 < best_d2
                best_d2, best_k = jnp.where(closer, d2, best_d2), jnp.where(closer, i, best_k)
        return self._on_segment(px, py, materialize(best_k))

    def _on_segment(self, px, py, k):
        ax, ay, ux, uy, ln, s0, h0, kap = (jnp.asarray(a)[k] for a in self._seg)
        rx, ry = px - ax, py - ay
        along = jnp.clip(rx * ux + ry * uy, 0.0, ln)
        return s0 + along, ux * ry - uy * rx, wrap_angle(h0 + kap * along), kap

    def point_at(self, s):
        """``(x, y, heading)`` of the track at arc length ``s`` (any shape; clamped to the ends)."""
        ax, ay, ux, uy, _, s0, h0, kap = self._seg
        s = jnp.clip(s, 0.0, np.float32(self.length))
        # index of the segment holding s: count of segment starts after the first at or before s
        k = materialize(sum0([(s >= s0[i]).astype(jnp.int32) for i in range(1, len(s0))])) \
            if len(s0) > 1 else jnp.zeros(jnp.shape(s), jnp.int32)
        ax, ay, ux, uy, s0, h0, kap = (jnp.asarray(a)[k] for a in (ax, ay, ux, uy, s0, h0, kap))
        along = s - s0
        return ax + along * ux, ay + along * uy, wrap_angle(h0 + kap * along)

    def curvature_at(self, s):
        """Curvature at arc length ``s`` (any shape): a sum of steps, no search."""
        kap, s0 = self._seg[7], self._seg[5]
        steps = np.diff(kap, prepend=np.float32(0.0))
        terms = [jnp.where(s >= s0[i], steps[i], 0.0) for i in range(len(s0)) if steps[i]]
        return sum0(terms) if terms else jnp.zeros(jnp.shape(s), jnp.float32)


@dataclass(frozen=True)
class Lane:
    """A straight traffic lane: a point on it, its heading, and lane coordinates along it."""

    origin: tuple[float, float]
    heading: float

    @property
    def direction(self) -> tuple[np.float32, np.float32]:
        return np.float32(np.cos(self.heading)), np.float32(np.sin(self.heading))

    def coords(self, px, py):
        """``(s, cte)``: distance along the lane from ``origin`` and signed offset (left > 0)."""
        ux, uy = self.direction
        rx, ry = px - np.float32(self.origin[0]), py - np.float32(self.origin[1])
        return rx * ux + ry * uy, ux * ry - uy * rx

    def point(self, s, offset=0.0):
        """World ``(x, y)`` at lane coordinate ``s`` and left offset ``offset``."""
        ux, uy = self.direction
        return (np.float32(self.origin[0]) + s * ux - offset * uy,
                np.float32(self.origin[1]) + s * uy + offset * ux)


@dataclass(frozen=True, eq=False)
class TrafficLanes:
    """Straight lanes holding ``cars_per_lane`` traffic cars each, cars numbered lane by lane.

    Every per-car method takes ``[M, *batch]`` arrays (M = lanes x cars_per_lane) and uses
    per-car numpy constants, so any number of lanes costs the same fused ops as one.
    """

    lanes: tuple[Lane, ...]
    cars_per_lane: int

    @property
    def num_cars(self) -> int:
        return len(self.lanes) * self.cars_per_lane

    def _per_car(self, values) -> np.ndarray:
        return np.repeat(np.asarray(values, np.float32), self.cars_per_lane)

    def _col(self, values, ndim: int) -> np.ndarray:
        return self._per_car(values).reshape((-1,) + (1,) * ndim)

    @cached_property
    def _consts(self):
        lanes = self.lanes
        return ([ln.origin[0] for ln in lanes], [ln.origin[1] for ln in lanes],
                [np.cos(ln.heading) for ln in lanes], [np.sin(ln.heading) for ln in lanes],
                [ln.heading for ln in lanes])

    def headings(self, ndim: int) -> np.ndarray:
        """``[M, 1...]`` lane heading of every car."""
        return self._col(self._consts[4], ndim)

    def direction(self, ndim: int):
        """``[M, 1...]`` lane direction (ux, uy) of every car."""
        return self._col(self._consts[2], ndim), self._col(self._consts[3], ndim)

    def coords(self, px, py):
        """``(s, cte)`` of ``[M, *batch]`` points, each in its car's lane (left offset > 0)."""
        nd = jnp.ndim(px) - 1
        ox, oy, ux, uy, _ = (self._col(c, nd) for c in self._consts)
        rx, ry = px - ox, py - oy
        return rx * ux + ry * uy, ux * ry - uy * rx

    def coords_of(self, px, py):
        """``(s, cte)`` of one point per env ``[*batch]`` in every car's lane: ``[M, *batch]``."""
        return self.coords(jnp.asarray(px)[None], jnp.asarray(py)[None])

    def point(self, s, offset):
        """World ``(x, y)`` of ``[M, *batch]`` lane coordinates and left offsets."""
        nd = jnp.ndim(s) - 1
        ox, oy, ux, uy, _ = (self._col(c, nd) for c in self._consts)
        return ox + s * ux - offset * uy, oy + s * uy + offset * ux

    def leader(self, a):
        """Per car, the value of the car ahead of it in its lane's loop (car i - 1; the first car
        of a lane follows the lane's last)."""
        n = self.cars_per_lane
        grouped = a.reshape((len(self.lanes), n, *a.shape[1:]))
        return jnp.roll(grouped, 1, axis=1).reshape(a.shape)

    def lane_sum(self, a):
        """Per car, the sum of ``a`` over the cars of its lane (unrolled adds)."""
        n = self.cars_per_lane
        grouped = a.reshape((len(self.lanes), n, *a.shape[1:]))
        total = sum0(jnp.swapaxes(grouped, 0, 1))  # [L, *batch]
        return jnp.repeat(total, n, axis=0)
