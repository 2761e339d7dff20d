"""SE(3) helpers: exponential map against the matrix exponential, gradients at tau = 0, conventions."""
import pytest
import torch

from rawslam_exp.engine.camera import apply_pose_delta, c2w_to_w2c, se3_exp, skew, w2c_to_c2w


def _twist_matrix(tau):
    X = torch.zeros(4, 4, dtype=tau.dtype)
    X[:3, :3] = skew(tau[3:])
    X[:3, 3] = tau[:3]
    return X


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-5, 1e-3, 0.05, 0.3, 1.0, 3.0])
@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-13), (torch.float32, 1e-6)])
def test_se3_exp_matches_matrix_exp(scale, dtype, tol):
    g = torch.Generator().manual_seed(int(scale * 1000) + 7)
    for _ in range(5):
        tau = torch.randn(6, generator=g, dtype=torch.float64) * scale
        ref = torch.linalg.matrix_exp(_twist_matrix(tau))
        got = se3_exp(tau.to(dtype))
        assert got.dtype == dtype
        assert (got.double() - ref).abs().max() < tol * max(1.0, ref.abs().max())


def test_se3_exp_matches_scipy_rotation():
    from scipy.spatial.transform import Rotation

    phi = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)
    T = se3_exp(torch.cat([torch.zeros(3, dtype=torch.float64), phi]))
    assert torch.allclose(T[:3, :3], torch.from_numpy(Rotation.from_rotvec(phi.numpy()).as_matrix()), atol=1e-14)


def test_se3_exp_gradient_at_zero_is_finite_and_matches_finite_differences():
    tau0 = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    W = torch.randn(4, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    (se3_exp(tau0) * W).sum().backward()
    assert torch.isfinite(tau0.grad).all()
    h = 1e-6
    fd = torch.zeros(6, dtype=torch.float64)
    for k in range(6):
        e = torch.zeros(6, dtype=torch.float64)
        e[k] = h
        fd[k] = ((se3_exp(e) * W).sum() - (se3_exp(-e) * W).sum()) / (2 * h)
    assert torch.allclose(tau0.grad, fd, atol=1e-8)
    # at zero the derivative is the generator: d/dtau_k exp(tau^) = G_k
    assert torch.autograd.gradcheck(se3_exp, (torch.zeros(6, dtype=torch.float64, requires_grad=True),))
    assert torch.autograd.gradcheck(se3_exp, (torch.full((6,), 0.02, dtype=torch.float64, requires_grad=True),))


def test_float32_gradient_at_zero_is_finite():
    tau = torch.zeros(6, requires_grad=True)
    se3_exp(tau).sum().backward()
    assert torch.isfinite(tau.grad).all()


def test_apply_pose_delta_left_multiplies_w2c():
    w2c = se3_exp(torch.tensor([0.1, 0.2, -0.3, 0.2, -0.1, 0.4], dtype=torch.float64))
    tau = torch.tensor([0.01, -0.02, 0.03, 0.002, 0.001, -0.003], dtype=torch.float64)
    assert torch.allclose(apply_pose_delta(w2c, tau), se3_exp(tau) @ w2c)
    assert torch.allclose(apply_pose_delta(w2c, torch.zeros(6, dtype=torch.float64)), w2c)


def test_c2w_w2c_roundtrip():
    T = se3_exp(torch.tensor([0.5, -1.0, 2.0, 0.3, 0.2, -0.7], dtype=torch.float64))
    inv = c2w_to_w2c(T)
    assert torch.allclose(inv @ T, torch.eye(4, dtype=torch.float64), atol=1e-14)
    assert torch.allclose(w2c_to_c2w(inv), T, atol=1e-14)
    batch = torch.stack([T, inv])
    assert torch.allclose(c2w_to_w2c(batch) @ batch, torch.eye(4, dtype=torch.float64).expand(2, 4, 4), atol=1e-14)


def test_se3_exp_rejects_wrong_shape():
    with pytest.raises(ValueError, match="shape"):
        se3_exp(torch.zeros(7))


@pytest.mark.parametrize("scale", [0.0, 1e-5, 0.03, 0.3, 2.0])  # both sides of the Taylor switch
def test_analytic_se3_exp_matches_the_readable_value_and_jacobian(scale):
    from rawslam_exp.engine.camera import se3_exp_analytic

    g = torch.Generator().manual_seed(int(scale * 1000))
    for _ in range(3):
        tau = torch.randn(6, generator=g, dtype=torch.float64) * scale
        torch.testing.assert_close(se3_exp_analytic(tau), se3_exp(tau), rtol=1e-12, atol=1e-14)
        ja = torch.autograd.functional.jacobian(se3_exp, tau)
        jb = torch.autograd.functional.jacobian(se3_exp_analytic, tau)
        torch.testing.assert_close(jb, ja, rtol=1e-10, atol=1e-13)
    assert torch.autograd.gradcheck(se3_exp_analytic, (torch.full((6,), 0.2, dtype=torch.float64, requires_grad=True),))
    assert se3_exp_analytic(torch.zeros(6, dtype=torch.float32)).dtype == torch.float32


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_analytic_pose_delta_at_zero_is_bit_identical(dtype):
    """Where the backbones evaluate (tau = 0, the increment folded after each step) the analytic path gives the
    readable value and gradient exactly, so trajectories do not move."""
    g = torch.Generator().manual_seed(3)
    w2c = se3_exp(torch.randn(6, generator=g, dtype=torch.float64)).to(dtype)
    weight = torch.randn(4, 4, generator=g, dtype=dtype)
    out = []
    for analytic in (False, True):
        tau = torch.zeros(6, dtype=dtype, requires_grad=True)
        T = apply_pose_delta(w2c, tau, analytic=analytic)
        (T * weight).sum().backward()
        out.append((T.detach(), tau.grad))
    assert torch.equal(out[0][0], out[1][0]) and torch.equal(out[0][1], out[1][1])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_analytic_exp_without_grad_is_the_nodes_value_bit_for_bit(dtype):
    """With nothing to differentiate (no_grad, or a tau that does not require grad) se3_exp_analytic skips the
    autograd node; the value must be the node's forward exactly, or folding an increment would move a trajectory."""
    g = torch.Generator().manual_seed(5)
    w2c = se3_exp(torch.randn(6, generator=g, dtype=torch.float64)).to(dtype)
    for scale in (1e-4, 1e-2, 0.5):
        tau = (scale * torch.randn(6, generator=g, dtype=torch.float64)).to(dtype)
        with_node = apply_pose_delta(w2c, tau.clone().requires_grad_(), analytic=True)
        assert with_node.grad_fn is not None
        with torch.no_grad():
            folded = apply_pose_delta(w2c, tau.clone().requires_grad_(), analytic=True)
        plain = apply_pose_delta(w2c, tau, analytic=True)
        assert folded.grad_fn is None and plain.grad_fn is None
        assert torch.equal(folded, with_node.detach()) and torch.equal(plain, with_node.detach())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_numpy_conversions_of_the_exponential_equal_torchs_bit_for_bit(dtype):
    """``_se3_exp_in_dtype`` casts a CPU increment to float64 and the matrix back with NumPy, and
    ``_skew_f64`` writes out the generator sum: the same bytes as torch's ``.to`` and the ``einsum`` (zeros,
    signed zeros and tiny angles included), for the matrix and the Jacobian."""
    import numpy as np

    from rawslam_exp.engine import camera

    def torch_path(tau, jacobian):
        v = tau.detach().to("cpu", torch.float64).numpy()
        W = np.einsum("k,kij->ij", v[3:], camera._GEN)
        assert np.array_equal(W, camera._skew_f64(v[3:]))
        T, jac = camera._se3_exp_f64(v, jacobian=jacobian)
        return torch.from_numpy(T.copy()).to(dtype=tau.dtype), jac

    rng = np.random.default_rng(0)
    for k in range(400):
        v = rng.normal(size=6) * 10.0 ** rng.uniform(-9, 0.5)
        v[rng.random(6) < 0.25] = 0.0
        if k % 5 == 0:
            v[rng.integers(6)] = -0.0
        tau = torch.tensor(v, dtype=dtype)
        for jacobian in (False, True):
            (a, ja), (b, jb) = camera._se3_exp_in_dtype(tau, jacobian), torch_path(tau, jacobian)
            assert a.dtype == b.dtype == dtype
            assert np.array_equal(a.numpy().view(np.uint8), b.numpy().view(np.uint8))
            assert (ja is None and jb is None) or np.array_equal(ja, jb)
