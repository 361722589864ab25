"""CHRELMS's deficit structure (closed_loop.Chrelms, MODEL.md "Strategies"): M_d = M_est + H M_hat
with M_est the moments of the controller's own last commanded activations, on a static posture."""
from __future__ import annotations

import numpy as np
import pytest

from fes_controller_node.closed_loop import Chrelms
from fes_controller_node.strategies import make_strategy
from fes_controller_node.strategy import Measurement
from fes_msgs_py.shoulder import ShoulderLoad

#: A static half-risen posture (ankle, knee, hip) [rad], at rest.
POSTURE = (0.05, 0.6, -0.6)
AT_REST = (0.0, 0.0, 0.0)
#: A shoulder load whose deficit the muscles can produce here [N, N, N m].
LOAD = ShoulderLoad(-3.0, 10.0, 0.0)


def tick(c: Chrelms, k: int, load: ShoulderLoad):
    return c.command(Measurement(0.01 * k, POSTURE, AT_REST, load))


def muscle_moments(c: Chrelms, activation: np.ndarray) -> np.ndarray:
    """A(phi, 0) a [N m]: the moments the activations give at the posture (A6-A10)."""
    return c.model.muscles.moment_matrix(POSTURE, AT_REST) @ activation


@pytest.mark.parametrize("compiled", [True, False])
def test_a_constant_deficit_is_taken_up_tick_by_tick(compiled):
    """Unfiltered (estimate_lowpass_s = 0): each tick asks for what the last activations give
    plus the deficit, so the muscles' moments grow by exactly M_hat per tick while feasible."""
    c = Chrelms(estimate_lowpass_s=0.0, compiled=compiled)
    given = []
    for k in range(5):
        s = tick(c, k, LOAD)
        assert s.debug["feasible"]
        given.append(muscle_moments(c, s.debug["activation"]))
    deficit = s.debug["moment_deficit_nm"]
    assert np.max(np.abs(deficit[1:])) > 1.0                         # a real deficit at knee and hip
    steps = np.diff(np.array(given), axis=0)
    np.testing.assert_allclose(steps[:, 1:], np.tile(deficit[1:], (4, 1)), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("compiled", [True, False])
def test_zero_deficit_holds_the_current_moments(compiled):
    """After a constant deficit, a zero one (the arms give nothing) keeps asking for the moments
    the muscles give now: the requested moments settle on the level reached, not on zero (the
    proportional reading drops to zero at once)."""
    c = Chrelms(compiled=compiled)                                    # default: low-pass 0.1 s
    for k in range(20):
        tick(c, k, LOAD)
    reached = muscle_moments(c, c.activation_estimate.copy())
    requested = [tick(c, 20 + k, ShoulderLoad()).debug["requested_moment_nm"].copy() for k in range(200)]
    np.testing.assert_allclose(requested[0], reached, rtol=1e-9, atol=1e-9)    # M_est, nothing added
    last = requested[-1]
    assert np.linalg.norm(last[1:]) > 0.5 * np.linalg.norm(reached[1:]) > 1.0  # held, not dropped
    np.testing.assert_allclose(requested[-1], requested[-2], rtol=1e-6, atol=1e-6)  # a fixed point
    prop = make_strategy("chrelms", structure="proportional", compiled=compiled)
    for k in range(20):
        prop.command(Measurement(0.01 * k, POSTURE, AT_REST, LOAD))
    zero = prop.command(Measurement(0.2, POSTURE, AT_REST, ShoulderLoad()))
    assert np.all(zero.debug["requested_moment_nm"][1:] == 0.0)


def test_the_low_pass_smooths_what_is_fed_back():
    """The activation estimate follows the commanded activations with tau = estimate_lowpass_s:
    after one tick 1 - exp(-T / tau) of the way."""
    c = Chrelms(estimate_lowpass_s=0.1, compiled=False)
    s = tick(c, 0, LOAD)
    np.testing.assert_allclose(c.activation_estimate, (1 - np.exp(-0.01 / 0.1)) * s.debug["activation"], rtol=1e-12)


@pytest.mark.parametrize("kw, match", [
    (dict(structure="both"), "structure must be one of"),
    (dict(estimate_lowpass_s=-0.1), "estimate_lowpass_s must be finite and >= 0"),
    (dict(h="lowpass", h_lowpass_s=0.0), "h_lowpass_s must be finite and > 0"),
    (dict(h="pid"), "h must be one of"),
])
def test_bad_chrelms_options(kw, match):
    with pytest.raises(ValueError, match=match):
        Chrelms(compiled=False, **kw)
