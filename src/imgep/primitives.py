"""Motion primitives: parameter vectors -> joint trajectories, batched.

Two controllers, both linear in their parameters before the final clip to [-1, 1], so each is
precomputed once as a basis and a rollout of N parameter vectors is one matrix product:

- ``dmp``: the paper's Dynamical Movement Primitive (7 basis functions + 1 end position per joint), with the
  equations of the authors' robot code (first-order relaxation, no velocity state; spec section 2).
- ``rbf``: the authors' simulation controller (7 Gaussian bumps per joint, no end position; spec section 1.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CONTROLLERS = ("dmp", "rbf")


@dataclass(frozen=True)
class DMP:
    """Discrete DMP as coded in the authors' robot code (APEX), one per joint.

    Parameters m in [-1, 1]^(8·J): J·7 weights (joint-major) then J end positions; weights are scaled by
    ``weight_scale`` (200), end positions by 1. y0 = 0 (the rest pose) is fixed, not a parameter.
    """

    n_joints: int = 7
    n_steps: int = 50
    n_basis: int = 7
    alpha_y: float = 25.0
    beta_y: float = 25.0 / 4.0
    alpha_x: float = 1.0
    weight_scale: float = 200.0
    _weight_basis: np.ndarray = field(init=False, repr=False, compare=False)
    _goal_basis: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a, b = dmp_response(self.n_steps, self.n_basis, self.alpha_y, self.beta_y, self.alpha_x)
        object.__setattr__(self, "_weight_basis", a * self.weight_scale)
        object.__setattr__(self, "_goal_basis", b)

    @property
    def n_params(self) -> int:
        return self.n_joints * (self.n_basis + 1)

    def trajectories(self, params: np.ndarray) -> np.ndarray:
        """(N, 8J) parameters in [-1, 1] -> (N, T, J) joint commands, clipped to [-1, 1]."""
        params = _check_params(params, self.n_params)
        n = params.shape[0]
        w = params[:, : self.n_joints * self.n_basis].reshape(n, self.n_joints, self.n_basis)
        g = params[:, self.n_joints * self.n_basis :]
        y = self._weight_basis @ w.transpose(0, 2, 1)  # (N, T, J)
        y += self._goal_basis[:, None] * g[:, None, :]
        return np.clip(y, -1.0, 1.0, out=y)


def dmp_centres_widths(n_basis: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Basis centres c_n = exp(-linspace(0.8, 0, N)) and widths h_n = 8 N² / c_n^1.5, both (N,)."""
    centres = np.exp(-np.linspace(0.8, 0.0, n_basis))
    widths = 8.0 * n_basis**2 / centres**1.5
    return centres, widths


def canonical_phase(n_steps: int, alpha_x: float = 1.0) -> np.ndarray:
    """Canonical system by explicit Euler, x_t = (1 - alpha_x·dt)^t for t = 0..T-1, shape (T,)."""
    return (1.0 - alpha_x / n_steps) ** np.arange(n_steps)


def dmp_response(
    n_steps: int, n_basis: int, alpha_y: float, beta_y: float, alpha_x: float
) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory response to each unit weight and to a unit end position.

    The code's update is y_{t+1} = y_t + dt²·(α_y β_y (g − y_t) + f_t) with f_t = x_t Σ ψ_n w_n / Σ ψ_n, and the
    rollout records y after each step. Since it is linear in (w, g) with y0 = 0, the recorded trajectory is
    y = A @ w + b·g. Returns A with shape (T, N) and b with shape (T,).
    """
    dt = 1.0 / n_steps
    x = canonical_phase(n_steps, alpha_x)
    centres, widths = dmp_centres_widths(n_basis)
    psi = np.exp(-widths * (x[:, None] - centres) ** 2)  # (T, N)
    forcing = x[:, None] * psi / psi.sum(axis=1, keepdims=True)  # (T, N): f_t per unit weight
    rate = alpha_y * beta_y * dt**2
    a = np.zeros((n_steps, n_basis))
    b = np.zeros(n_steps)
    ya, yb = np.zeros(n_basis), 0.0
    for t in range(n_steps):
        ya = ya + dt**2 * forcing[t] - rate * ya
        yb = yb + rate * (1.0 - yb)
        a[t], b[t] = ya, yb
    return a, b


@dataclass(frozen=True)
class RBF:
    """The authors' simulation controller: q_j(t) = clip(Σ_k B_k(t) θ[j, k], -1, 1), θ reshaped joint-major."""

    n_joints: int = 7
    n_steps: int = 50
    n_basis: int = 7
    sdev: float = 10.0
    _basis: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_basis", rbf_basis(self.n_steps, self.n_basis, self.sdev))

    @property
    def n_params(self) -> int:
        return self.n_joints * self.n_basis

    def trajectories(self, params: np.ndarray) -> np.ndarray:
        """(N, J·K) parameters in [-1, 1] -> (N, T, J) joint commands, clipped to [-1, 1]."""
        params = _check_params(params, self.n_params)
        theta = params.reshape(params.shape[0], self.n_joints, self.n_basis)
        y = self._basis @ theta.transpose(0, 2, 1)  # (N, T, J)
        return np.clip(y, -1.0, 1.0, out=y)


def rbf_basis(n_steps: int = 50, n_basis: int = 7, sdev: float = 10.0) -> np.ndarray:
    """Gaussian bumps B_k(t), shape (T, K): impulses at w(k+1) + ⌊w/4⌋ (w = ⌊T/K⌋) on a zero array of length
    ⌊1.25 T⌋, Gaussian-filtered (zero padding), divided by the global maximum, first T steps kept."""
    from scipy.ndimage import gaussian_filter1d  # deferred: only the rbf controller needs scipy

    width = n_steps // n_basis
    impulses = np.zeros((n_basis, int(1.25 * n_steps)))
    impulses[np.arange(n_basis), width * np.arange(1, n_basis + 1) + width // 4] = 1.0
    bumps = gaussian_filter1d(impulses, sdev, axis=1, mode="constant")
    bumps /= bumps.max()
    return np.ascontiguousarray(bumps[:, :n_steps].T)


Controller = DMP | RBF


def make_controller(name: str, *, n_joints: int = 7, n_steps: int = 50) -> Controller:
    """The named controller ('dmp' or 'rbf') for an arm of ``n_joints`` over ``n_steps`` steps."""
    if name == "dmp":
        return DMP(n_joints=n_joints, n_steps=n_steps)
    if name == "rbf":
        return RBF(n_joints=n_joints, n_steps=n_steps)
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


def _check_params(params: np.ndarray, n_params: int) -> np.ndarray:
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[1] != n_params:
        raise ValueError(f"parameters must have shape (N, {n_params}), got {params.shape}")
    return params
