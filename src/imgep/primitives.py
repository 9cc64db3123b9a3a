"""Motion primitives: parameter vectors -> joint trajectories, batched.

Two controllers, both linear in their parameters before the final clip to [-1, 1], so each is
precomputed once as a basis and a rollout of N parameter vectors is a weighted sum of its columns (``basis_sum``):

- ``dmp``: the paper's Dynamical Movement Primitive (7 basis functions + 1 end position per joint), with the
  equations of the authors' robot code (first-order relaxation, no velocity state; spec section 2).
- ``rbf``: the authors' simulation controller (7 Gaussian bumps per joint, no end position; spec section 1.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imgep.portable import exp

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
    _basis: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a, b = dmp_response(self.n_steps, self.n_basis, self.alpha_y, self.beta_y, self.alpha_x)
        # (T, N + 1): the weights' responses, then the end position's, in a joint's parameter order
        object.__setattr__(self, "_basis", np.column_stack([a * self.weight_scale, b]))

    @property
    def n_params(self) -> int:
        return self.n_joints * (self.n_basis + 1)

    def trajectories(self, params: np.ndarray) -> np.ndarray:
        """(N, 8J) parameters in [-1, 1] -> (N, T, J) joint commands, clipped to [-1, 1] (a view of the joint-major
        array of ``joint_trajectories``)."""
        return self.time_major_trajectories(params).transpose(2, 0, 1)

    def time_major_trajectories(self, params: np.ndarray) -> np.ndarray:
        """(N, 8J) parameters in [-1, 1] -> (T, J, N) joint commands, clipped to [-1, 1]."""
        params = _check_params(params, self.n_params)
        n, j = params.shape[0], self.n_joints
        coeffs = np.empty((n, j, self.n_basis + 1))
        coeffs[:, :, :-1] = params[:, : j * self.n_basis].reshape(n, j, self.n_basis)
        coeffs[:, :, -1] = params[:, j * self.n_basis :]
        return basis_sum(self._basis, coeffs)


def dmp_centres_widths(n_basis: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Basis centres c_n = exp(-linspace(0.8, 0, N)) and widths h_n = 8 N² / c_n^1.5, both (N,).

    Like every constant here, computed with ``imgep.portable`` and plain arithmetic (c^1.5 as c·√c), so that the
    bases have the same bits on every CPU.
    """
    centres = exp(-np.linspace(0.8, 0.0, n_basis))
    widths = 8.0 * n_basis * n_basis / (centres * np.sqrt(centres))
    return centres, widths


def canonical_phase(n_steps: int, alpha_x: float = 1.0) -> np.ndarray:
    """Canonical system by explicit Euler, x_t = (1 - alpha_x·dt)^t for t = 0..T-1 (one product per step), (T,)."""
    x = np.full(n_steps, 1.0 - alpha_x / n_steps)
    x[0] = 1.0
    return np.cumprod(x)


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
    offset = x[:, None] - centres
    psi = exp(-widths * (offset * offset))  # (T, N)
    forcing = x[:, None] * psi / np.cumsum(psi, axis=1)[:, -1:]  # (T, N): f_t per unit weight
    dt2 = dt * dt
    rate = alpha_y * beta_y * dt2
    a = np.zeros((n_steps, n_basis))
    b = np.zeros(n_steps)
    ya, yb = np.zeros(n_basis), 0.0
    for t in range(n_steps):
        ya = ya + dt2 * forcing[t] - rate * ya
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
        """(N, J·K) parameters in [-1, 1] -> (N, T, J) joint commands, clipped to [-1, 1] (a view of the
        time-major array of ``time_major_trajectories``)."""
        return self.time_major_trajectories(params).transpose(2, 0, 1)

    def time_major_trajectories(self, params: np.ndarray) -> np.ndarray:
        """(N, J·K) parameters in [-1, 1] -> (T, J, N) joint commands, clipped to [-1, 1]."""
        params = _check_params(params, self.n_params)
        return basis_sum(self._basis, params.reshape(params.shape[0], self.n_joints, self.n_basis))


def rbf_basis(n_steps: int = 50, n_basis: int = 7, sdev: float = 10.0) -> np.ndarray:
    """Gaussian bumps B_k(t), shape (T, K): impulses at w(k+1) + ⌊w/4⌋ (w = ⌊T/K⌋) on a zero array of length
    ⌊1.25 T⌋, Gaussian-filtered (zero padding), divided by the global maximum, first T steps kept.

    The filter of an impulse is the filter's kernel, so each bump is scipy's ``gaussian_filter1d`` kernel (radius
    ⌊4σ + 0.5⌋, weights exp(−i²/2σ²) normalised to sum 1) placed at its centre, computed with ``imgep.portable``.
    """
    width = n_steps // n_basis
    length = int(1.25 * n_steps)
    radius = int(4.0 * sdev + 0.5)
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    kernel = exp(-0.5 / (sdev * sdev) * (offsets * offsets))
    kernel /= np.cumsum(kernel)[-1]
    bumps = np.zeros((n_basis, length))
    for k, centre in enumerate(width * np.arange(1, n_basis + 1) + width // 4):
        lo, hi = max(centre - radius, 0), min(centre + radius + 1, length)
        bumps[k, lo:hi] = kernel[lo - centre + radius : hi - centre + radius]
    bumps /= bumps.max()
    return np.ascontiguousarray(bumps[:, :n_steps].T)


BLOCK = 128  # episodes per block of the kinematics: its (T, J, B) arrays stay in the cache
_SUM_BLOCK = 512  # episodes per block of ``basis_sum``: fewer, larger calls (measured fastest on 2 cores)
_ONE_PRODUCT = 32  # up to this many episodes, ``basis_sum`` forms all its products in one call


def basis_sum(basis: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """clip(Σ_k basis[t, k]·coeffs[n, j, k], -1, 1): (T, K) basis, (N, J, K) coefficients -> (T, J, N).

    The products are added over k in order, one elementwise addition at a time, never through BLAS, whose kernels
    (FMA or not, AVX-512 or not) round differently on each CPU: every machine gets the same bits.
    """
    n, j, k = coeffs.shape
    steps = basis.shape[0]
    out = np.empty((steps, j, n))
    columns = basis.T[:, :, None, None]  # (K, T, 1, 1)
    width = min(n, _SUM_BLOCK)
    total = out if n <= width else np.empty((steps, j, width))  # contiguous: the strided columns of out are slow
    term = np.empty((steps, j, width))
    for start in range(0, n, width):
        c = np.ascontiguousarray(coeffs[start : start + width].transpose(2, 1, 0))  # (K, J, B)
        block, part = total[..., : c.shape[-1]], term[..., : c.shape[-1]]
        if c.shape[-1] <= _ONE_PRODUCT:  # few episodes: every product in one call, then the sums in order
            products = columns * c[:, None]  # (K, T, J, B)
            np.add(products[0], products[1], out=block)
            for col in range(2, k):
                block += products[col]
        else:
            np.multiply(columns[0], c[0], out=block)
            for col in range(1, k):
                np.multiply(columns[col], c[col], out=part)
                block += part
        if total is not out:
            out[..., start : start + width] = block
    return np.clip(out, -1.0, 1.0, out=out)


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
