import numpy as np
import pytest

from imgep.primitives import DMP, RBF, canonical_phase, dmp_centres_widths, make_controller, rbf_basis


def reference_dmp(weights: np.ndarray, goal: float, n_steps: int) -> np.ndarray:
    """Step-by-step integration of the authors' DMP for one joint (effective weights, (K,)); returns (T,)."""
    dt = 1.0 / n_steps
    centres, widths = dmp_centres_widths(len(weights))
    y, out = 0.0, []
    for t in range(n_steps):
        x = (1.0 - dt) ** t
        psi = np.exp(-widths * (x - centres) ** 2)
        f = x * (psi @ weights) / psi.sum()
        y = y + dt**2 * (25.0 * 6.25 * (goal - y) + f)
        out.append(y)
    return np.array(out)


def test_dmp_basis_constants_match_spec():
    centres, widths = dmp_centres_widths(7)
    np.testing.assert_allclose(centres, [0.4493, 0.5134, 0.5866, 0.6703, 0.7659, 0.8752, 1.0], atol=1e-4)
    np.testing.assert_allclose(widths, [1301.5, 1065.6, 872.4, 714.3, 584.8, 478.8, 392.0], atol=0.1)
    assert canonical_phase(40)[39] == pytest.approx(0.3725, abs=1e-4)


def test_dmp_relaxation_values_match_spec():
    """With w = 0 and g = 1 (T = 40), y reaches 0.098, 0.642, 0.872, 0.984 at steps 0, 9, 19, 39."""
    dmp = DMP(n_joints=1, n_steps=40)
    params = np.zeros((1, 8))
    params[0, 7] = 1.0
    y = dmp.trajectories(params)[0, :, 0]
    np.testing.assert_allclose(y[[0, 9, 19, 39]], [0.098, 0.642, 0.872, 0.984], atol=1e-3)


def test_dmp_linear_form_equals_step_by_step_integration(rng):
    dmp = DMP(n_joints=7, n_steps=50)
    params = rng.uniform(-1, 1, (5, 56)) * 0.01  # small, so that nothing is clipped
    traj = dmp.trajectories(params)
    for n in range(5):
        for j in range(7):
            ref = reference_dmp(200.0 * params[n, 7 * j : 7 * j + 7], params[n, 49 + j], 50)
            np.testing.assert_allclose(traj[n, :, j], ref, rtol=1e-10, atol=1e-12)


def test_dmp_parameter_layout_weights_then_goals():
    dmp = DMP()
    params = np.zeros((1, 56))
    params[0, 49 + 3] = 0.5  # end position of joint 3 only
    traj = dmp.trajectories(params)[0]
    assert np.all(traj[:, [0, 1, 2, 4, 5, 6]] == 0)
    assert traj[-1, 3] == pytest.approx(0.5 * (1 - (1 - 0.0625) ** 50), rel=1e-9)


def test_dmp_clips_and_covers_the_joint_range(rng):
    traj = DMP().trajectories(rng.uniform(-1, 1, (2000, 56)))
    assert traj.shape == (2000, 50, 7)
    assert traj.min() == -1.0 and traj.max() == 1.0
    assert 0.45 < traj[:, -1].std() < 0.75  # spec: final joint std about 0.59 for the sim DMP


def test_rbf_basis_matches_spec_check_numbers():
    basis = rbf_basis(50, 7, 10.0)
    assert basis.shape == (50, 7)
    np.testing.assert_allclose(basis[0], [0.726, 0.325, 0.089, 0.015, 0.002, 0, 0], atol=1e-3)
    np.testing.assert_allclose(basis.sum(axis=1)[[0, 25, 49]], [1.16, 3.51, 2.42], atol=0.01)
    peaks = basis.argmax(axis=0)
    np.testing.assert_array_equal(peaks[:6], [8, 15, 22, 29, 36, 43])
    assert peaks[6] == 49  # the last centre (50) lies just outside the window


def test_rbf_clips_about_a_quarter_of_commands(rng):
    rbf = RBF()
    params = rng.uniform(-1, 1, (4000, 49))
    raw = rbf_basis() @ params.reshape(-1, 7, 7).transpose(0, 2, 1)
    assert 0.20 < np.mean(np.abs(raw) > 1) < 0.26  # spec: about 23 %
    traj = rbf.trajectories(params)
    np.testing.assert_allclose(traj, np.clip(raw, -1, 1), rtol=0, atol=1e-14)  # BLAS sums in another order


def test_rbf_joint_major_layout():
    params = np.zeros((1, 49))
    params[0, 7 * 2 + 0] = 1.0  # joint 2, first bump
    traj = RBF().trajectories(params)[0]
    np.testing.assert_allclose(traj[:, 2], rbf_basis()[:, 0])
    assert np.all(np.delete(traj, 2, axis=1) == 0)


def test_controllers_by_name_and_bad_inputs():
    assert make_controller("dmp").n_params == 56
    assert make_controller("rbf").n_params == 49
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        make_controller("pid")
    with pytest.raises(ValueError, match=r"shape \(N, 56\)"):
        DMP().trajectories(np.zeros((3, 49)))
