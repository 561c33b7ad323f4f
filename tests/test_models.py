"""Process model, exact discretisation and lumped mechanics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lsim

from fswmpc.models.discrete import DelayedBlock, discretize, zoh_delayed
from fswmpc.models.mechanics import LumpedMechanics, with_compliance, with_stiffness
from fswmpc.process import (
    force_factors,
    force_state_space,
    frequency_response,
    steady_state_gain,
    temperature_factors,
)


def test_static_gains(recipe):
    G = steady_state_gain(recipe.model)
    assert G[0, 0] == pytest.approx(0.04)  # degC/rpm
    assert G[1, 1] == pytest.approx(500.0)  # N/mm
    assert G[0, 1] == pytest.approx(0.04 * 0.5 * 500.0)  # z* -> T through the force
    assert G[1, 0] == pytest.approx(0.0)


def test_factor_response_matches_state_space(recipe):
    m = recipe.model
    w = np.logspace(-2, 2, 50)
    A, B, C, D = force_state_space(m)
    ss = np.array([(C @ np.linalg.solve(1j * x * np.eye(2) - A, B) + D)[0, 0] for x in w])
    exact = force_factors(m).response(w) * np.exp(1j * w * m.Td_F)  # remove the delay
    assert np.allclose(ss, exact, rtol=1e-9)
    # the delay is exp(-j w Td), not an approximation
    G = frequency_response(m, w)
    assert np.allclose(G[:, 1, 1], force_factors(m).response(w))
    assert np.allclose(np.abs(G[:, 0, 0]), temperature_factors(m).magnitude(w))


@pytest.mark.parametrize("delay", [0.2, 0.2255, 0.0337])
def test_zoh_fractional_delay_is_exact(recipe, delay):
    """The discretised step response equals the continuous one sampled, for any delay."""
    A, B, C, D = force_state_space(recipe.model)
    Ts = 0.01
    z = zoh_delayed(A, B, C, D, Ts, delay)
    n = 400
    x = np.zeros(2)
    y = np.zeros(n)
    for k in range(n):
        u0 = 1.0 if k - z.m >= 0 else 0.0
        u1 = 1.0 if k - z.m - 1 >= 0 else 0.0
        y[k] = C.ravel() @ x + D[0, 0] * (u0 if z.m_out == z.m else u1)
        x = z.Phi @ x + z.G0.ravel() * u0 + z.G1.ravel() * u1
    t = np.arange(n) * Ts
    tf = np.linspace(0, t[-1], 40001)
    _, yc, _ = lsim((A, B, C, D), (tf >= delay).astype(float), tf)
    # away from the feedthrough jump at t = delay the samples agree to round-off
    away = np.abs(t - delay) > 1.01 * Ts
    assert np.allclose(y[away], np.interp(t[away], tf, yc), atol=0.2)  # N on a ~500 N step; lsim's own error


def test_delayed_block_chunks_equal_one_sample_recursion(recipe):
    A, B, C, D = force_state_space(recipe.model)
    blk = DelayedBlock(A, B, C, D, 0.001, 0.2255)
    z = blk.z
    rng = np.random.default_rng(0)
    N = 1500
    u = np.concatenate([np.zeros(z.m + 2), rng.standard_normal(N)])
    x = np.zeros(2)
    ref = []
    for k in range(z.m + 2, z.m + 2 + N):
        feed = u[k - z.m] if z.m_out == z.m else u[k - z.m - 1]
        ref.append(C.ravel() @ x + D[0, 0] * feed)
        x = z.Phi @ x + z.G0.ravel() * u[k - z.m] + z.G1.ravel() * u[k - z.m - 1]
    out, k = [], z.m + 2
    for n in [50, 7, 225, 1, 200] * 30:
        n = min(n, z.m + 2 + N - k)
        if n <= 0:
            break
        out.append(blk.advance(u, k, n))
        k += n
    assert np.allclose(np.concatenate(out), ref, atol=1e-9)


def test_discrete_mimo_model_matches_frequency_response(recipe):
    m = recipe.model.replace(Kp_Z=1e-3)  # exercise both couplings
    dm = discretize(m, 0.05)
    assert dm.nx == 1 + 2 + 8 + 6
    w = np.array([0.05, 0.3, 1.0])
    G = frequency_response(m, w)
    for i, x in enumerate(w):
        zq = np.exp(1j * x * dm.Ts)
        H = dm.C @ np.linalg.solve(zq * np.eye(dm.nx) - dm.A, dm.B) + dm.D
        # sampled coupling: agreement to a few percent well below the Nyquist frequency
        assert np.allclose(H, G[i], rtol=0.05, atol=1e-3 * np.abs(G[i]).max())
    dc = dm.C @ np.linalg.solve(np.eye(dm.nx) - dm.A, dm.B)
    assert np.allclose(dc, steady_state_gain(m), rtol=1e-6)


def test_lumped_mechanics(recipe):
    m = recipe.model
    mech = LumpedMechanics.from_model(m)
    assert mech.compliance_mm_per_kN == pytest.approx(2.0)  # 1/K_F = 1/(500 N/mm)
    assert mech.wn == pytest.approx(m.wn)
    assert mech.zeta == pytest.approx(m.zeta)
    assert with_stiffness(m, 1.0) == m
    stiff = with_stiffness(m, 4.0)
    assert stiff.K_F == pytest.approx(2000.0)
    assert stiff.fn_hz == pytest.approx(1.4)
    assert stiff.zeta == pytest.approx(0.1)
    assert with_compliance(m, 0.05).K_F == pytest.approx(20000.0)
    with pytest.raises(ValueError):
        with_stiffness(m, 0.0)
