"""The simulated arena: a top-down pymunk world where the ErgoJr's links push a tennis ball round its trough.

Units are millimetres, kilograms and seconds (pymunk's default ``collision_slop`` of 0.1 then means 0.1 mm). The
robot base sits at the origin, the arena centre, and x, y are the base frame's axes of ``kinematics``.

Model (robot spec §2.4):

- the ball is a dynamic circle held in its trough by hard groove limits (a ``SlideJoint`` to the centre) and a
  weak radial spring with a flat bottom (the trough's slope, applied as a force every step);
- rolling resistance is viscous (a force and a torque that keep exp(−rolling_damping·dt) of the velocity and
  spin per step) plus a small Coulomb term; a slow ball on the trough's flat bottom is stopped exactly (velocity
  and spin set to 0);
- each link with a part whose lower surface is below the ball's top is one kinematic ``Segment`` over that part;
  at every step its body is posed at the link's first joint at the step's end row, with the velocity and spin
  that carried it there, so the solver transfers momentum. A ``pre_solve`` callback replaces pymunk's 2D overlap
  by the 3D sphere–cylinder one (``contact_gap``) and drops the pair where they do not touch in 3D. Links with
  no low part wait far out of reach; arm shapes collide with the ball only (never with the walls or each other).

Episodes resume exactly: ``Arena.run`` builds a fresh space from the (5,) state [x, y, vx, vy, spin] whenever it
needs physics, so an episode depends on its input state and path only. Work that cannot change the ball is
skipped: while the ball is at rest, rows of the path where no link part is low and close enough to touch it are
not simulated, and an episode with no such rows at all returns without building a space.

The same bits on every CPU: pymunk (Chipmunk) is compiled once for x86-64 and computes with +, −, ×, / and sqrt,
but it takes sines and cosines of body angles and powers of the damping from the C library, whose results differ
between CPUs with and without FMA. So no body here ever turns (the links' segments are rotated by their own
coordinates and their bodies keep angle 0; the ball is a circle centred on its body, which its turning cannot
move), the viscous damping is applied as a force (pymunk's own is 1, whose power is exactly 1), and every angle
and trigonometric value of ours comes from ``imgep.portable``. Chipmunk's remaining powers are two constants per
space (``collision_bias``, the groove's ``error_bias``), checked in the suite on a C library without FMA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from imgep.envs.ergojr.kinematics import forward_kinematics
from imgep.errors import check_settings
from imgep.portable import atan2, exp, sincos

LINKS = ((1, 2), (2, 3), (3, 4), (4, 5))  # rows of forward_kinematics: m3→m4, m4→m5, m5→m6, m6→tip (the head)
BALL_TYPE, ARM_TYPE, WALL_TYPE = 1, 2, 3  # pymunk collision types
_BALL_BIT, _ARM_BIT, _WALL_BIT = 0b001, 0b010, 0b100  # shape filter categories
_PARK_MM = 1.0e6  # links with no part low enough wait this far out
_SCREEN_MM = 0.1  # float32 kinematics err by < 1e-4 mm: rows above the contact height by more need no exact ones


@dataclass(frozen=True)
class ArenaConfig:
    """Every constant of the arena; lengths in mm, masses in kg, times in s."""

    ball_radius: float = 33.5  # ITF tennis ball, Ø 65.4–68.6 mm
    ball_mass: float = 0.058  # ITF: 56.0–59.4 g
    ball_friction: float = 0.6  # (spec §2.4)
    ball_elasticity: float = 0.4  # (estimate; spec §2.4: 0.3–0.5)
    track_radius: float = 145.0  # centre line of the ball's trough (estimate, from the APEX joystick poses)
    track_play: float = 20.0  # hard radial limits of the groove either side of the centre line (estimate)
    trough_flat: float = 1.0  # half-width of the trough's flat bottom, where the slope pushes nothing (estimate)
    trough_stiffness: float = 8.0  # N/m (= kg/s²): radial pull of the slope beyond the flat (estimate; 5–10)
    trough_damping: float = 0.8  # kg/s: radial damping by the trough walls (estimate)
    # rolling resistance, viscous (1/s: v ∝ exp(−t·rolling_damping)) plus Coulomb (μ_r, deceleration μ_r·g); tuned
    # together so that a 0.6 m/s kick rolls ≈95° and stops after ≈2.1 s (estimate; spec §2.4)
    rolling_damping: float = 2.3
    rolling_friction: float = 0.0005
    gravity: float = 9810.0  # mm/s², for the Coulomb term only (the view is top-down)
    stop_speed: float = 3.0  # mm/s: a slower ball on the flat bottom of the trough is stopped (spec §2.4)
    stop_spin: float = 0.1  # rad/s: a slower spin about the vertical is stopped
    base_radius: float = 45.0  # robot base obstacle at the centre (estimate)
    rim_radius: float = 228.0  # inner face of the arena rim (the printed ring covers r ≈ 43–231 mm; estimate)
    rim_segments: int = 32  # the rim is a polygon of this many segments
    link_radii: tuple[float, ...] = (12.0, 12.0, 12.0, 15.0)  # half-thickness of m3→m4, m4→m5, m5→m6, head (estimate)
    arm_friction: float = 0.5  # (estimate)
    arm_elasticity: float = 0.3  # (estimate)
    # height of the ball's top above the robot's base plate (2 · ball_radius if the arena floor is level with the
    # plate, which nobody measured: calibrate it); a link collides only where its lower surface is below it
    contact_height: float = 67.0
    contact_margin: float = 5.0  # extra reach of the planar test that decides which path rows need physics
    dt: float = 1.0 / 240.0  # physics step; one path row per step, so it must equal MotorConfig.dt
    iterations: int = 10  # pymunk solver iterations
    overlap_correction: float = 0.2  # share of an overlap the solver removes per step (pymunk's default: 0.026)
    groove_correction: float = 0.2  # share of a groove-limit violation removed per step (pymunk's default: 0.026)
    steps_per_period: int = 36  # physics steps per control period: track samples and the rest checks
    reseed_distance: float = 250.0  # a ball farther from the centre is put back (as APEX's V-REP sim did)
    jam_tolerance: float = 5.0  # a ball this far outside the groove limits was forced out: jammed, re-seeded
    moved_threshold: float = 0.5  # the ball "moved" if it ends farther than this from where it started

    def __post_init__(self) -> None:
        positive = ("ball_radius", "ball_mass", "track_radius", "dt", "gravity", "base_radius", "rim_radius")
        checks = {name: (getattr(self, name) > 0, "must be > 0") for name in positive}
        non_negative = ("trough_flat", "trough_stiffness", "trough_damping", "rolling_damping",
                        "rolling_friction", "stop_speed", "stop_spin", "contact_margin", "jam_tolerance",
                        "moved_threshold")  # fmt: skip
        checks |= {name: (getattr(self, name) >= 0, "must be >= 0") for name in non_negative}
        checks |= {
            "overlap_correction": (0 < self.overlap_correction < 1, "must be in (0, 1)"),
            "groove_correction": (0 < self.groove_correction < 1, "must be in (0, 1)"),
            "track_play": (0 <= self.track_play < self.track_radius, "must be >= 0 and < track_radius"),
            "rim_segments": (self.rim_segments >= 8, "must be >= 8"),
            "link_radii": (len(self.link_radii) == len(LINKS) and min(self.link_radii) > 0, "must be 4 radii > 0"),
            "iterations": (self.iterations > 0, "must be a positive integer"),
            "steps_per_period": (self.steps_per_period > 0, "must be a positive integer"),
            "reseed_distance": (self.reseed_distance > self.track_radius, "must be > track_radius"),
        }
        check_settings(checks, self)


@dataclass(frozen=True)
class ArenaResult:
    """One episode of the arena."""

    state: np.ndarray  # (5,) [x mm, y mm, vx mm/s, vy mm/s, spin rad/s] at the end
    moved: bool  # the ball ended more than moved_threshold from where the physics started it
    contact: bool  # an arm link touched the ball
    rolled_s: float  # seconds simulated after the path, with the arm still, until the ball came to rest
    steps: int  # physics steps done
    track: np.ndarray | None  # (k, 2) ball positions every steps_per_period steps (path, then settling), or None
    reseeded: bool  # the ball was put back on the track (it was off the track or jammed, before or after)


def initial_state(config: ArenaConfig, rng: np.random.Generator) -> np.ndarray:
    """A ball at rest on the trough's centre line at a uniformly random angle, (5,)."""
    return _on_track(rng.uniform(-np.pi, np.pi), config)


def _on_track(angle: float, config: ArenaConfig) -> np.ndarray:
    """A ball at rest on the trough's centre line at ``angle`` (radians), (5,)."""
    sin, cos = sincos(np.array(angle))
    return np.array([config.track_radius * float(cos), config.track_radius * float(sin), 0.0, 0.0, 0.0])


def off_track(state: np.ndarray, config: ArenaConfig) -> bool:
    """Whether a (5,) state needs re-seeding: not finite, farther than reseed_distance from the centre, or jammed
    (more than jam_tolerance outside the groove limits, which only an arm forcing it can do)."""
    if not np.isfinite(state).all():
        return True
    radius = math.sqrt(state[0] * state[0] + state[1] * state[1])
    outside = abs(radius - config.track_radius) - config.track_play
    return radius > config.reseed_distance or outside > config.jam_tolerance


@dataclass(frozen=True)
class ArmGeometry:
    """The links' parts below the contact height at some rows of a path, in mm in the arena plane.

    Arrays are (R, 4) or (R, 4, 2) over rows and LINKS. Along a link, u runs from 0 at its first joint to 1 at the
    next; the part in [low, high] has its lower surface below the contact height (none where not ``active``).
    """

    start: np.ndarray  # (R, 4, 2) projected first joint
    step: np.ndarray  # (R, 4, 2) projected link vector, first joint -> next
    height: np.ndarray  # (R, 4, 2) z of the first and the next joint
    active: np.ndarray  # (R, 4) some part of the link is low enough to touch the ball
    low: np.ndarray  # (R, 4) u where the low part starts
    high: np.ndarray  # (R, 4) u where it ends

    def low_part(self) -> np.ndarray:
        """(R, 4, 2, 3) the 3D end points of each link's low part (meaningless where not active)."""
        bounds = np.stack([self.low, self.high], axis=-1)[..., None]  # (R, 4, 2, 1)
        xy = self.start[:, :, None, :] + bounds * self.step[:, :, None, :]
        z = self.height[..., :1] + bounds[..., 0] * (self.height[..., 1:] - self.height[..., :1])
        return np.concatenate([xy, z[..., None]], axis=-1)

    def distances(self, centre: np.ndarray) -> np.ndarray:
        """(R, 4) distance in mm from the (2,) point to each link's low part (axis to point); inf where none."""
        a = self.start + self.low[..., None] * self.step
        ab = (self.high - self.low)[..., None] * self.step
        along = _dot2(centre - a, ab) / np.maximum(_dot2(ab, ab), 1e-12)
        gap = a + np.clip(along, 0.0, 1.0)[..., None] * ab - centre
        return np.where(self.active, np.sqrt(_dot2(gap, gap)), np.inf)


def _dot2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u·v over a last axis of 2, as two products and one sum (no einsum or BLAS, whose order varies)."""
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def arm_points_mm(path_deg: np.ndarray) -> np.ndarray:
    """Joint positions (S, 6) in degrees -> arm points (S, 6, 3) in mm, in the rows of POINT_NAMES."""
    return forward_kinematics(path_deg) * 1000.0


def arm_geometry(points_mm: np.ndarray, config: ArenaConfig) -> ArmGeometry:
    """Clip the links of (R, 6, 3) arm points to the contact height: a link's axis counts as low where its z is
    below contact_height + its radius; the low part of a straight link is one interval of u."""
    first, second = points_mm[:, _LINK_FIRST], points_mm[:, _LINK_SECOND]
    threshold = config.contact_height + np.asarray(config.link_radii)
    z0, z1 = first[..., 2], second[..., 2]
    below0, below1 = z0 < threshold, z1 < threshold
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = np.clip((threshold - z0) / (z1 - z0), 0.0, 1.0)  # only used where exactly one end is low
    low = np.where(below0, 0.0, crossing)
    high = np.where(below1, 1.0, crossing)
    heights = np.stack([z0, z1], axis=-1)
    return ArmGeometry(first[..., :2], (second - first)[..., :2], heights, below0 | below1, low, high)


_LINK_FIRST = [link[0] for link in LINKS]
_LINK_SECOND = [link[1] for link in LINKS]


class Arena:
    """The arena physics; ``run`` plays one episode of arm motion from a ball state."""

    def __init__(self, config: ArenaConfig | None = None) -> None:
        self.config = config or ArenaConfig()

    def run(
        self,
        state: np.ndarray,
        path_deg: np.ndarray,
        settle_seconds: float = 0.0,
        *,
        rng: np.random.Generator | None = None,
        record_track: bool = False,
    ) -> ArenaResult:
        """Play one episode: the arm follows ``path_deg`` (S, 6), joint positions in degrees at every physics step
        (row 0 is where it starts), then stays still until the ball is at rest or ``settle_seconds`` have passed.

        ``state`` is the (5,) ball state before. A ball off the track or jammed (``off_track``), before or after,
        is put back at rest on the centre line at a random angle from ``rng`` (at its own angle if rng is None).
        """
        cfg = self.config
        ball = np.asarray(state, dtype=np.float64)
        path = np.asarray(path_deg, dtype=np.float64)
        if ball.shape != (5,) or path.ndim != 2 or path.shape[1] != 6 or len(path) < 1:
            raise ValueError(f"expected state (5,) and path (S, 6), got {ball.shape} and {path.shape}")
        if settle_seconds < 0:
            raise ValueError(f"settle_seconds must be >= 0, got {settle_seconds}")
        reseeded = off_track(ball, cfg)
        if reseeded:
            ball = reseed(ball, cfg, rng)
        episode = _Episode(cfg, ball, path, record_track)
        episode.play(settle_seconds)
        final = episode.ball_state()
        dx, dy = final[0] - ball[0], final[1] - ball[1]
        moved = math.sqrt(dx * dx + dy * dy) > cfg.moved_threshold
        if off_track(final, cfg):
            final, reseeded = reseed(final, cfg, rng), True
        return ArenaResult(
            state=final,
            moved=bool(moved),
            contact=episode.contact,
            rolled_s=episode.settle_steps * cfg.dt,
            steps=episode.steps,
            track=episode.track(),
            reseeded=bool(reseeded),
        )


def reseed(state: np.ndarray, config: ArenaConfig, rng: np.random.Generator | None) -> np.ndarray:
    """A ball at rest back on the centre line, (5,): at a random angle from ``rng``, or at the angle of ``state``
    when rng is None (of the +x axis when that angle is undefined)."""
    if rng is not None:
        return initial_state(config, rng)
    x, y = state[:2] if np.isfinite(state[:2]).all() else (1.0, 0.0)
    return _on_track(float(atan2(np.array(y), np.array(x))), config)


class _Episode:
    """One run of the arena along a path; the physics is built only when something can move the ball."""

    def __init__(self, config: ArenaConfig, state: np.ndarray, path: np.ndarray, record_track: bool) -> None:
        self.cfg, self.path = config, path
        self._state = state.copy()  # the ball while no space exists
        self.space: pymunk.Space | None = None
        self.steps = self.settle_steps = 0
        self.contact = False
        self._samples: dict[int, tuple[float, float]] | None = {} if record_track else None
        self._settle_samples: list[tuple[float, float]] = []
        self._reach = config.ball_radius + np.asarray(config.link_radii) + config.contact_margin  # (4,)
        self._reachable: tuple[tuple[float, float], np.ndarray] | None = None
        self._friction = config.rolling_friction * config.ball_mass * config.gravity  # Coulomb force, kg·mm/s²
        # the slope holds a stopped ball up to this far from the centre line, where its pull exceeds the friction
        self._hold = config.trough_flat + (
            self._friction / config.trough_stiffness if config.trough_stiffness else math.inf
        )

    # -- state --------------------------------------------------------------------------------------------------

    def ball_state(self) -> np.ndarray:
        """(5,) [x, y, vx, vy, spin] of the ball now."""
        if self.space is None:
            return self._state.copy()
        (x, y), (vx, vy) = self.ball.position, self.ball.velocity
        return np.array([x, y, vx, vy, self.ball.angular_velocity]) + 0.0  # + 0.0: no negative zeros

    def _at_rest(self) -> bool:
        """Whether the ball is stopped (after applying the stop rule)."""
        if self.space is None:
            return not self._state[2:].any()
        self._stop_if_slow(*self.ball.position, *self.ball.velocity)
        return self.ball.velocity == (0.0, 0.0) and self.ball.angular_velocity == 0.0

    def _position(self) -> tuple[float, float]:
        return (float(self._state[0]), float(self._state[1])) if self.space is None else tuple(self.ball.position)

    def track(self) -> np.ndarray | None:
        """(k, 2) ball positions at the path rows that are multiples of steps_per_period, then while settling."""
        if self._samples is None:
            return None
        path = [self._samples[row] for row in sorted(self._samples)]
        return np.array(path + self._settle_samples, dtype=np.float64).reshape(-1, 2)

    def _sample_still(self, first: int, last: int) -> None:
        """Record the unchanging ball position at the sampled rows in [first, last]."""
        if self._samples is not None:
            period = self.cfg.steps_per_period
            position = self._position()
            for row in range(-(-first // period) * period, last + 1, period):
                self._samples[row] = position

    # -- what needs physics -------------------------------------------------------------------------------------

    def play(self, settle_seconds: float) -> None:
        """Run the path, then settle, skipping whatever cannot change the ball."""
        cfg, last = self.cfg, len(self.path) - 1
        # the exact kinematics only where a float32 estimate puts a link near the contact height (or lower)
        threshold = cfg.contact_height + max(cfg.link_radii)
        rough = forward_kinematics(self.path, screen=True)[:, 1:, 2] * 1000.0
        self._low_rows, self._low_geometry = np.flatnonzero((rough < threshold + _SCREEN_MM).any(axis=1)), None
        if len(self._low_rows):
            points = arm_points_mm(self.path[self._low_rows])
            is_low = (points[:, 1:, 2] < threshold).any(axis=1)
            self._low_rows = self._low_rows[is_low]
            self._low_geometry = arm_geometry(points[is_low], cfg) if is_low.any() else None
        row = 0
        while row < last:
            if self._at_rest():  # the ball cannot move before a link comes within reach: jump there
                nearby = self._reachable_rows(row)
                if len(nearby) == 0:
                    break
                start = max(int(nearby[0]) - 1, row)
                if start > row:
                    self._sample_still(row, start)
                    row = start
            row = self._simulate(row, min(row + cfg.steps_per_period, last))
        self._sample_still(row, last)
        if settle_seconds > 0 and not self._at_rest():
            self._settle(round(settle_seconds / cfg.dt))

    def _reachable_rows(self, first: int) -> np.ndarray:
        """Rows >= first (ascending) where some low link part is within reach of the ball where it is now."""
        if self._low_geometry is None:
            return self._low_rows
        position = self._position()
        if self._reachable is None or self._reachable[0] != position:
            near = (self._low_geometry.distances(np.array(position)) < self._reach).any(axis=1)
            self._reachable = (position, self._low_rows[near])
        rows = self._reachable[1]
        return rows[np.searchsorted(rows, first) :]

    # -- the physics ----------------------------------------------------------------------------------------------

    def _simulate(self, first: int, last: int) -> int:
        """Step the physics from path row ``first`` to ``last`` (> first); returns ``last``."""
        if self.space is None:
            self._build()
        active, motion = self._motion(first, last)
        period, samples = self.cfg.steps_per_period, self._samples
        for k in range(last - first):
            self._drive(active[k], motion[k])
            self._step()
            if samples is not None and (first + k + 1) % period == 0:
                samples[first + k + 1] = tuple(self.ball.position)
        return last

    def _settle(self, max_steps: int) -> None:
        """The arm holds the last row; step until the ball is at rest or max_steps are done."""
        if self.space is None:
            self._build()
        last = len(self.path) - 1
        active, motion = self._motion(last, last)
        self._drive(active[0], motion[0])
        while self.settle_steps < max_steps and not self._at_rest():
            self._step()
            self.settle_steps += 1
            if self._samples is not None and self.settle_steps % self.cfg.steps_per_period == 0:
                self._settle_samples.append(tuple(self.ball.position))

    def _motion(self, first: int, last: int) -> tuple[list[list[bool]], list[list[float]]]:
        """The links' motion over the steps from row ``first`` to ``last`` (one still step when they are equal).

        Per step and link: whether it is active at the step's end row, and the numbers ``_drive`` reads: the body's
        [x, y] at the end row (the link's first joint), [vx, vy, spin] from the start row to the end row, the low
        part at the end row as a segment [x0, y0, x1, y1] relative to the body, along the link's own direction (so
        the body never turns), then the low part's 3D end points (for the contact test).
        """
        geometry = arm_geometry(arm_points_mm(self.path[first : last + 1]), self.cfg)
        step = geometry.step
        ends = np.stack([geometry.low, geometry.high], axis=-1)[..., None] * step[..., None, :]  # (R, 4, 2, 2)
        ends = ends.reshape(*geometry.low.shape, 4)
        low_part = geometry.low_part().reshape(*geometry.low.shape, 6)
        if first == last:
            still = np.zeros(geometry.low.shape + (3,))
            motion = np.concatenate([geometry.start, still, ends, low_part], axis=-1)
            return geometry.active.tolist(), motion.tolist()
        angle = atan2(step[..., 1], step[..., 0])
        velocity = (geometry.start[1:] - geometry.start[:-1]) / self.cfg.dt
        turn = np.remainder(angle[1:] - angle[:-1] + np.pi, 2.0 * np.pi) - np.pi
        # a link seen end-on has no direction in the plane: it does not spin through that
        length2 = _dot2(step, step)
        spin = np.where(np.minimum(length2[1:], length2[:-1]) > 1.0, turn / self.cfg.dt, 0.0)
        motion = np.concatenate([geometry.start[1:], velocity, spin[..., None], ends[1:], low_part[1:]], axis=-1)
        return geometry.active[1:].tolist(), motion.tolist()

    def _drive(self, active: list[bool], motion: list[list[float]]) -> None:
        """Pose each active link at this step's end row, with the velocity and spin that carried it there (which the
        solver reads), and give it its low part; park the others out of reach."""
        for index, (body, segment) in enumerate(self._links):
            if active[index]:
                x, y, vx, vy, spin, x0, y0, x1, y1 = motion[index][:9]
                body.position, body.velocity, body.angular_velocity = (x, y), (vx, vy), spin
                segment.unsafe_set_endpoints((x0, y0), (x1, y1))
                self._parked[index] = False
                self._low_parts[index] = motion[index][9:]
            elif not self._parked[index]:
                body.position, body.velocity, body.angular_velocity = (_PARK_MM * (index + 2), _PARK_MM), (0, 0), 0
                self._parked[index] = True

    def _stop_if_slow(self, x: float, y: float, vx: float, vy: float) -> bool:
        """The stop rule on the ball at (x, y) with velocity (vx, vy): a ball slower than stop_speed where the slope
        cannot overcome the rolling friction (the flat bottom, a little beyond) is stopped, and a spin slower than
        stop_spin too. Returns whether it was."""
        cfg, ball = self.cfg, self.ball
        speed, radius = math.sqrt(vx * vx + vy * vy), math.sqrt(x * x + y * y)
        if speed >= cfg.stop_speed or abs(radius - cfg.track_radius) > self._hold:
            return False
        if vx or vy:
            ball.velocity = (0.0, 0.0)
        spin = ball.angular_velocity
        if spin and abs(spin) < cfg.stop_spin:
            ball.angular_velocity = 0.0
        return True

    def _step(self) -> None:
        """One physics step: the viscous rolling resistance, and unless the stop rule holds the ball, the trough's
        slope and the Coulomb rolling friction, all as a force."""
        cfg, ball = self.cfg, self.ball
        (x, y), (vx, vy) = ball.position, ball.velocity
        if self._stop_if_slow(x, y, vx, vy):
            (vx, vy), push_x, push_y = ball.velocity, 0.0, 0.0
        else:
            radius = math.sqrt(x * x + y * y)
            offset = radius - cfg.track_radius
            push = -cfg.trough_damping * (x * vx + y * vy) / radius  # radial, outwards positive
            if abs(offset) > cfg.trough_flat:
                push -= cfg.trough_stiffness * math.copysign(abs(offset) - cfg.trough_flat, offset)
            speed = math.sqrt(vx * vx + vy * vy)
            drag = self._friction / speed if speed > 0.0 else 0.0
            push_x, push_y = push * x / radius - drag * vx, push * y / radius - drag * vy
        ball.force = (push_x - self._viscous * vx, push_y - self._viscous * vy)
        ball.torque = -self._viscous_spin * ball.angular_velocity
        self.space.step(cfg.dt)
        self.steps += 1

    def _build(self) -> None:
        """A fresh space with the ball in its current state and the links parked: nothing survives from earlier
        runs, which is the resume guarantee."""
        cfg = self.cfg
        space = pymunk.Space()
        space.iterations = cfg.iterations
        # pymunk's error biases are the fraction of an overlap (of a constraint error) left after one second
        space.collision_bias = (1.0 - cfg.overlap_correction) ** (1.0 / cfg.dt)
        # the viscous damping as a force and a torque: pymunk's own would take the C library's pow() every step
        keep = float(exp(np.array(-cfg.rolling_damping * cfg.dt)))  # fraction of velocity kept per step
        ball = pymunk.Body(cfg.ball_mass, pymunk.moment_for_circle(cfg.ball_mass, 0.0, cfg.ball_radius))
        x, y, vx, vy, spin = self._state.tolist()
        ball.position, ball.velocity, ball.angular_velocity = (x, y), (vx, vy), spin
        shape = pymunk.Circle(ball, cfg.ball_radius)
        shape.friction, shape.elasticity, shape.collision_type = cfg.ball_friction, cfg.ball_elasticity, BALL_TYPE
        shape.filter = pymunk.ShapeFilter(categories=_BALL_BIT, mask=_ARM_BIT | _WALL_BIT)
        inner, outer = cfg.track_radius - cfg.track_play, cfg.track_radius + cfg.track_play
        groove = pymunk.SlideJoint(space.static_body, ball, (0.0, 0.0), (0.0, 0.0), inner, outer)
        groove.error_bias = (1.0 - cfg.groove_correction) ** (1.0 / cfg.dt)
        self._viscous = cfg.ball_mass * (1.0 - keep) / cfg.dt
        self._viscous_spin = ball.moment * (1.0 - keep) / cfg.dt
        space.add(ball, shape, groove, *self._walls(space.static_body))
        self.space, self.ball = space, ball
        self._links = [self._link(index) for index in range(len(LINKS))]
        self._parked = [True] * len(LINKS)
        self._low_parts: list[list[float]] = [[0.0] * 6 for _ in LINKS]  # each link's low part now, 3D
        self._link_of = {segment: index for index, (_, segment) in enumerate(self._links)}
        space.on_collision(BALL_TYPE, ARM_TYPE, pre_solve=self._contact_depth)

    def _walls(self, static: pymunk.Body) -> list[pymunk.Shape]:
        """The robot base and the arena rim, a polygon of segments whose inner faces touch rim_radius."""
        cfg = self.cfg
        thickness = 2.0
        sin, cos = sincos(2.0 * np.pi * np.arange(cfg.rim_segments + 1) / cfg.rim_segments)
        corner = (cfg.rim_radius + thickness) / float(sincos(np.array(np.pi / cfg.rim_segments))[1])
        corners = list(zip((corner * cos).tolist(), (corner * sin).tolist(), strict=True))
        walls = [pymunk.Circle(static, cfg.base_radius)]
        walls += [pymunk.Segment(static, a, b, thickness) for a, b in zip(corners, corners[1:], strict=False)]
        for wall in walls:
            wall.friction, wall.elasticity, wall.collision_type = cfg.ball_friction, cfg.ball_elasticity, WALL_TYPE
            wall.filter = pymunk.ShapeFilter(categories=_WALL_BIT, mask=_BALL_BIT)
        return walls

    def _link(self, index: int) -> tuple[pymunk.Body, pymunk.Segment]:
        """A parked kinematic link that collides with the ball only."""
        cfg = self.cfg
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position_func = _posed_by_drive  # never integrated, so never turned (see the module's docstring)
        body.position = (_PARK_MM * (index + 2), _PARK_MM)
        segment = pymunk.Segment(body, (0.0, 0.0), (0.0, 0.0), cfg.link_radii[index])
        segment.friction, segment.elasticity, segment.collision_type = cfg.arm_friction, cfg.arm_elasticity, ARM_TYPE
        segment.filter = pymunk.ShapeFilter(categories=_ARM_BIT, mask=_BALL_BIT)
        self.space.add(body, segment)
        return body, segment

    def _contact_depth(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        """Replace pymunk's 2D overlap of ball and link by the 3D one (``contact_gap``); ignore the pair when
        they do not touch in 3D (the link passes above the ball's shoulder)."""
        cfg = self.cfg
        index = self._link_of[arbiter.shapes[1]]
        centre = self.ball.position
        radius, height = cfg.link_radii[index], cfg.contact_height - cfg.ball_radius
        gap, normal = contact_gap(centre, self._low_parts[index], radius, cfg.ball_radius, height)
        arbiter.process_collision = gap < 0.0  # pymunk keeps this flag from step to step: set it every time
        if gap >= 0.0:
            return
        self.contact = True
        if normal is None:  # the link axis passes through the ball's centre line: keep pymunk's normal
            normal = tuple(arbiter.normal)
        touch = (centre[0] + normal[0] * cfg.ball_radius, centre[1] + normal[1] * cfg.ball_radius)
        inside = (touch[0] + normal[0] * gap, touch[1] + normal[1] * gap)
        point = pymunk.ContactPoint(pymunk.Vec2d(*touch), pymunk.Vec2d(*inside), gap)
        arbiter.contact_point_set = pymunk.ContactPointSet(pymunk.Vec2d(*normal), (point,))


def contact_gap(
    centre: tuple[float, float], low_part: list[float], link_radius: float, ball_radius: float, ball_height: float
) -> tuple[float, tuple[float, float] | None]:
    """How far (mm) the ball at ``centre`` must move sideways to just touch a link, negative when they overlap, and
    the horizontal unit normal from the ball towards the link (None when undefined).

    ``low_part`` is the 3D segment [x0, y0, z0, x1, y1, z1] of the link's axis below the contact height, and the
    ball's centre is ``ball_height`` above the base plate. The axis point nearest the ball's centre sets the height
    z; a cylinder of ``link_radius`` at height z touches the sphere at the horizontal distance
    D(z) = sqrt((ball_radius + link_radius)² − (z − ball_height)²): full size level with the ball's centre, zero
    above its top, so a link coming down grows into the ball's outline instead of appearing inside it.
    """
    x0, y0, z0, x1, y1, z1 = low_part
    cx, cy = centre
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
    length2 = dx * dx + dy * dy + dz * dz
    u = ((cx - x0) * dx + (cy - y0) * dy + (ball_height - z0) * dz) / length2 if length2 > 1e-12 else 0.0
    u = min(max(u, 0.0), 1.0)
    hx, hy, z = x0 + u * dx - cx, y0 + u * dy - cy, z0 + u * dz
    reach, rise = ball_radius + link_radius, z - ball_height
    reach2 = reach * reach - rise * rise  # products, not ** (the C library's pow)
    distance = math.sqrt(hx * hx + hy * hy)
    gap = distance - math.sqrt(reach2) if reach2 > 0.0 else math.inf
    return gap, ((hx / distance, hy / distance) if distance > 1e-9 else None)


def _posed_by_drive(body: pymunk.Body, dt: float) -> None:
    """A link body's position step: none, since ``_Episode._drive`` poses it at every step."""
