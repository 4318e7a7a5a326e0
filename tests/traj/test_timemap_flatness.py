"""Time map τ ↔ T (round trip, gradient, C² at 0) and the flatness map."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.traj import flatness, timemap

SETTINGS = settings(max_examples=50, deadline=None)


@SETTINGS
@given(tau=st.floats(-50.0, 50.0))
def test_round_trip_and_positive(tau):
    T = timemap.tau_to_T(tau)
    assert T > 0.0
    assert timemap.T_to_tau(T) == pytest.approx(tau, abs=1e-8 * max(1.0, abs(tau) ** 2))
    assert timemap.tau_to_T_scalar(tau) == pytest.approx(float(T), rel=1e-15)


@SETTINGS
@given(T=st.floats(1e-3, 1e3))
def test_inverse_round_trip(T):
    assert timemap.tau_to_T(timemap.T_to_tau(T)) == pytest.approx(T, rel=1e-9)


@SETTINGS
@given(tau=st.floats(-20.0, 20.0))
def test_gradient_matches_finite_differences(tau):
    h = 1e-6
    fd = (timemap.tau_to_T(tau + h) - timemap.tau_to_T(tau - h)) / (2 * h)
    g = timemap.dT_dtau(tau)
    assert g > 0.0
    assert g == pytest.approx(fd, rel=1e-5, abs=1e-9)
    assert timemap.dT_dtau_scalar(tau) == pytest.approx(float(g), rel=1e-14)


def test_twice_continuous_at_zero():
    h = 1e-5
    assert timemap.tau_to_T(0.0) == 1.0
    assert timemap.dT_dtau(h) == pytest.approx(timemap.dT_dtau(-h), abs=1e-4)
    second = lambda t: (timemap.dT_dtau(t + 1e-7) - timemap.dT_dtau(t - 1e-7)) / 2e-7  # noqa
    assert second(1e-3) == pytest.approx(second(-1e-3), abs=1e-2)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_torch_time_map_is_the_numpy_one_and_differentiates_to_dT_dtau(dtype):
    """One body for both libraries: on torch tensors the maps give the numpy values (to the
    dtype's round-off), keep dtype, invert each other, and autograd's dT/dτ is dT_dtau (the
    τ ≤ 0 branch included, where the other branch is evaluated too)."""
    import torch

    dt = getattr(torch, dtype)
    tau = torch.linspace(-4.0, 4.0, 41, dtype=dt, requires_grad=True)
    T = timemap.tau_to_T(tau)
    assert T.dtype == dt and torch.is_tensor(T)
    rtol = 1e-15 if dtype == "float64" else 1e-6
    np.testing.assert_allclose(T.detach().double().numpy(),
                               timemap.tau_to_T(tau.detach().double().numpy()), rtol=rtol)
    (g,) = torch.autograd.grad(T.sum(), tau)
    assert torch.isfinite(g).all()
    np.testing.assert_allclose(g.double().numpy(), timemap.dT_dtau(tau.detach().double().numpy()),
                               rtol=10 * rtol)
    torch.testing.assert_close(timemap.dT_dtau(tau.detach()), g)
    torch.testing.assert_close(timemap.T_to_tau(T.detach()), tau.detach())
    Ts = torch.tensor([0.05, 0.5, 1.0, 2.0, 30.0], dtype=dt)
    np.testing.assert_allclose(timemap.T_to_tau(Ts).double().numpy(),
                               timemap.T_to_tau(Ts.double().numpy()), rtol=rtol, atol=rtol)


def test_flatness_hover_and_tilt():
    hover = np.zeros(3)
    assert flatness.thrust(hover) == pytest.approx(flatness.GRAVITY)
    assert flatness.tilt(hover) == pytest.approx(0.0)
    side = np.array([flatness.GRAVITY, 0.0, 0.0])  # 45° tilt
    assert flatness.tilt(side) == pytest.approx(np.pi / 4)
    assert flatness.thrust(side) == pytest.approx(np.sqrt(2) * flatness.GRAVITY)
    free_fall = np.array([0.0, 0.0, -flatness.GRAVITY])
    assert flatness.thrust(free_fall) == 0.0
    assert np.isfinite(flatness.tilt(free_fall))
    assert np.allclose(flatness.body_z(free_fall), [0, 0, 1])
