"""The MIMO process model of equations (7)-(8), built from a recipe's ``[model]``.

Inputs: commanded spindle speed w* [rpm] and commanded vertical tool position
z* [mm]; outputs: interface temperature T [degC] and axial force F [N]; all
deviations from the operating point. Frequency responses use the exact delays
exp(-j w Td); nothing here is a Pade stand-in unless its name says ``pade``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:  # python-control costs about 1 s to import: only where a transfer function is asked for
    import control


class ModelParams(Protocol):
    """Table 1's numbers, as the recipe's ``[model]`` holds them (:class:`fswmpc.recipe.ModelParams`).

    Only read for its numbers: the recipe's [model] exports this model (``ModelParams.to_statespace``),
    so the equations sit below the recipe and never import it, not even for a type.
    """

    Kp_T: float
    tau_T: float
    Td_T: float
    Kp_W: float
    Kp_Z: float
    K_F: float
    tau_z: float
    zeta: float
    fn_hz: float
    Td_F: float


#: The coupled model's signals, named as a run's columns (:class:`fswmpc.trace.Trace`): deviations
#: from ``[operating_point]``.
INPUTS = ("rpm_cmd", "z_cmd_mm")
OUTPUTS = ("T_degC", "F_N")


@dataclass(frozen=True)
class Factors:
    """A SISO response as a product of standard factors (exact, analytic phase).

    gain * s^-integrators * prod 1/(tau s+1) * prod (tau s+1) * prod wn^2/(s^2+2 zeta wn s+wn^2)
    * exp(-delay s). The phase is summed factor by factor, so it is continuous
    in frequency with no unwrapping, which makes margin searches exact.
    """

    gain: float
    integrators: int = 0
    lags: tuple[float, ...] = ()
    leads: tuple[float, ...] = ()
    resonances: tuple[tuple[float, float], ...] = ()  # (wn rad/s, zeta)
    delay: float = 0.0

    def magnitude(self, w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        m = np.full_like(w, abs(self.gain)) / np.power(w, self.integrators)
        for tau in self.lags:
            m = m / np.hypot(1.0, w * tau)
        for tau in self.leads:
            m = m * np.hypot(1.0, w * tau)
        for wn, zeta in self.resonances:
            m = m * wn**2 / np.hypot(wn**2 - w**2, 2 * zeta * wn * w)
        return m

    def phase(self, w: np.ndarray) -> np.ndarray:
        """Unwrapped phase in rad."""
        w = np.asarray(w, dtype=float)
        p = np.full_like(w, np.pi if self.gain < 0 else 0.0) - self.integrators * np.pi / 2
        for tau in self.lags:
            p = p - np.arctan(w * tau)
        for tau in self.leads:
            p = p + np.arctan(w * tau)
        for wn, zeta in self.resonances:
            p = p - np.arctan2(2 * zeta * wn * w, wn**2 - w**2)
        return p - w * self.delay

    def response(self, w: np.ndarray) -> np.ndarray:
        return self.magnitude(w) * np.exp(1j * self.phase(w))

    def scaled(self, k: float) -> Factors:
        return Factors(self.gain * k, self.integrators, self.lags, self.leads, self.resonances, self.delay)

    def with_integrator(self, gain: float) -> Factors:
        """This response behind an integral controller gain/s."""
        return Factors(self.gain * gain, self.integrators + 1, self.lags, self.leads, self.resonances, self.delay)

    def tf(self) -> control.TransferFunction:
        """The delay-free rational part as a python-control transfer function."""
        import control

        s = control.tf("s")
        g = control.tf([self.gain], [1.0])
        for _ in range(self.integrators):
            g = g / s
        for tau in self.lags:
            g = g / (tau * s + 1)
        for tau in self.leads:
            g = g * (tau * s + 1)
        for wn, zeta in self.resonances:
            g = g * wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)
        return control.minreal(g, verbose=False) if self.integrators == 0 else g

    def pade_tf(self, order: int) -> control.TransferFunction:
        """Rational part times an order-``order`` Pade approximation of the delay."""
        import control

        num, den = control.pade(self.delay, order)
        return self.tf() * control.tf(num, den)


def temperature_factors(m: ModelParams) -> Factors:
    """T / (w* + Kp_W F), equation (7), degC/rpm."""
    return Factors(m.Kp_T, lags=(m.tau_T,), delay=m.Td_T)


def force_factors(m: ModelParams) -> Factors:
    """F / (z* + Kp_Z T), equation (8), N/mm."""
    leads = (m.tau_z, m.tau_z) if m.tau_z > 0 else ()
    return Factors(m.K_F, leads=leads, resonances=((m.wn, m.zeta),), delay=m.Td_F)


def frequency_response(m: ModelParams, w: np.ndarray) -> np.ndarray:
    """Coupled 2x2 response G(jw), shape (len(w), 2, 2): rows (T, F), columns (w*, z*).

    Solves T = a (w + Kp_W F), F = b (z + Kp_Z T) at every frequency, exact delays.
    """
    a = temperature_factors(m).response(w)
    b = force_factors(m).response(w)
    det = 1.0 - a * b * m.Kp_W * m.Kp_Z
    G = np.empty((len(np.atleast_1d(w)), 2, 2), dtype=complex)
    G[:, 0, 0] = a / det
    G[:, 0, 1] = a * m.Kp_W * b / det
    G[:, 1, 0] = b * m.Kp_Z * a / det
    G[:, 1, 1] = b / det
    return G


def steady_state_gain(m: ModelParams) -> np.ndarray:
    """DC gain matrix of the coupled model [[dT/dw, dT/dz], [dF/dw, dF/dz]]."""
    return frequency_response(m, np.array([1e-9]))[0].real


def force_state_space(m: ModelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Delay-free (A, B, C, D) of the force block (8), N per mm of input."""
    num = m.K_F * m.wn**2 * np.polymul([m.tau_z, 1.0], [m.tau_z, 1.0])
    den = np.array([1.0, 2 * m.zeta * m.wn, m.wn**2])
    D = num[0] / den[0]
    r = num - D * den  # strictly proper remainder: r[1] s + r[2]
    A = np.array([[0.0, 1.0], [-den[2], -den[1]]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[r[2], r[1]]])
    return A, B, C, np.array([[D]])


def temperature_state_space(m: ModelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Delay-free (A, B, C, D) of the temperature block (7), degC per rpm of input."""
    return (
        np.array([[-1.0 / m.tau_T]]),
        np.array([[m.Kp_T / m.tau_T]]),
        np.array([[1.0]]),
        np.array([[0.0]]),
    )


def to_statespace(m: ModelParams) -> control.StateSpace:
    """The coupled model (7)-(8) without its delays as one python-control state space.

    Inputs ``rpm_cmd`` (w*) and ``z_cmd_mm`` (z*), outputs ``T_degC`` and ``F_N``, all deviations
    from the operating point: the two blocks of :func:`temperature_state_space` and
    :func:`force_state_space` closed through the couplings (Kp_W F into the spindle-speed input,
    Kp_Z T into the z* input), so it has three states. The delays are left out because a rational
    model cannot hold them exactly; :func:`to_frd` has them.
    """
    import control

    blocks = control.append(control.ss(*temperature_state_space(m)), control.ss(*force_state_space(m)))
    coupling = np.array([[0.0, m.Kp_W], [m.Kp_Z, 0.0]])
    sys = control.feedback(blocks, coupling, sign=1)
    return control.ss(sys, inputs=list(INPUTS), outputs=list(OUTPUTS), name="fsw_process")


def to_tf(m: ModelParams) -> control.TransferFunction:
    """:func:`to_statespace` as a 2x2 python-control transfer function (each entry minimal)."""
    import control

    g = control.minreal(control.tf(to_statespace(m)), verbose=False)
    return control.tf(g, inputs=list(INPUTS), outputs=list(OUTPUTS), name="fsw_process")


def default_omega(m: ModelParams) -> np.ndarray:
    """Frequencies [rad/s] from a hundredth of the slowest corner to ten times the resonance."""
    lo = 0.01 / max(m.tau_T, 1.0 / m.wn)
    return np.logspace(np.log10(lo), np.log10(10.0 * m.wn), 500)


def to_frd(m: ModelParams, omega: np.ndarray | None = None) -> control.FrequencyResponseData:
    """The coupled model's exact frequency response, delays as exp(-j w Td) (no Pade), as a
    python-control ``FrequencyResponseData`` at ``omega`` rad/s (default :func:`default_omega`).

    It is :func:`frequency_response`, so margins and Bode plots from it agree with ``fswmpc analyze``.
    """
    import control

    w = default_omega(m) if omega is None else np.asarray(omega, dtype=float)
    G = frequency_response(m, w).transpose(1, 2, 0)  # (outputs, inputs, frequencies)
    return control.FrequencyResponseData(G, w, inputs=list(INPUTS), outputs=list(OUTPUTS), name="fsw_process")
