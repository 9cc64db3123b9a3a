"""A picture of one Arm-2-Balls state for people (notebooks, figures): the arm, the ball, the distractor, the grasp
radius and a goal, drawn with matplotlib in the conventions of the agent's observation (``imgep.envs.render``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imgep.envs.arm2balls import Arm2BallsConfig, arm_points
from imgep.envs.render import as_point, check_radius, check_size


def render_human(
    q: np.ndarray | None,
    ball: np.ndarray,
    distractor: np.ndarray,
    *,
    goal: np.ndarray | None = None,
    link_lengths: Sequence[float] = Arm2BallsConfig.link_lengths,
    size: int = 320,
    object_size: float = 0.1,
    ball_radius: float = 0.17,
    distractor_radius: float = 0.15,
) -> np.ndarray:
    """Render one state for humans with matplotlib (Agg, no pyplot state).

    Same colours and axes convention as :func:`render_observations` (black background, world
    ``[-1, 1]^2``, +y down).  The arm is a green polyline with joint dots, the grasp radius a thin
    circle around the ball, the goal a light-grey cross.

    Args:
        q: (7,) joint commands in [-1, 1] (one per link), or None to omit the arm.
        ball: (2,) ball position (x, y).
        distractor: (2,) distractor position (x, y).
        goal: optional (2,) ball goal position.
        link_lengths: (7,) link lengths.
        size: output side in pixels.
        object_size: grasp radius drawn around the ball (world units).
        ball_radius: ball radius (world units).
        distractor_radius: distractor radius (world units).

    Returns:
        (size, size, 3) uint8 RGB image.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    size = check_size(size)
    ball_p = as_point(ball, "ball")
    dist_p = as_point(distractor, "distractor")
    goal_p = None if goal is None else as_point(goal, "goal")
    grasp = check_radius(object_size, "object_size")
    rb = check_radius(ball_radius, "ball_radius")
    rd = check_radius(distractor_radius, "distractor_radius")
    pts = None if q is None else arm_points(q, link_lengths)

    dpi = 100.0
    fig = Figure(figsize=(size / dpi, size / dpi), dpi=dpi, facecolor="black")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_facecolor("black")
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(1.0, -1.0)  # +y down, as in the observation
    ax.set_aspect("equal")
    ax.set_axis_off()

    ax.add_patch(Circle(tuple(ball_p), rb, facecolor=(1.0, 1.0, 0.0), edgecolor="none", zorder=1))
    ax.add_patch(Circle(tuple(dist_p), rd, facecolor=(0.0, 0.0, 1.0), edgecolor="none", zorder=2))
    ax.add_patch(Circle(tuple(ball_p), grasp, facecolor="none", edgecolor=(1.0, 0.45, 0.0), linewidth=1.0, zorder=3))
    if pts is not None:
        ax.plot(pts[:, 0], pts[:, 1], color=(0.0, 0.8, 0.0), linewidth=3, zorder=4, solid_capstyle="round")
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            linestyle="none",
            marker="o",
            markersize=3.5,
            color=(0.6, 1.0, 0.6),
            zorder=5,
        )
    if goal_p is not None:
        ax.plot(
            [goal_p[0]],
            [goal_p[1]],
            linestyle="none",
            marker="x",
            markersize=9,
            markeredgewidth=2,
            color=(0.85, 0.85, 0.85),
            zorder=6,
        )

    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3]
    # Guard against off-by-one figure sizes from float inches * dpi.
    out = np.zeros((size, size, 3), dtype=np.uint8)
    h, w = min(size, img.shape[0]), min(size, img.shape[1])
    out[:h, :w] = img[:h, :w]
    return out
