"""python-control StateSpace wrappers: named signals, matrices, frequency responses."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from formtrack.analysis import (
    closed_loop_statespace,
    discrete_loop,
    error_dynamics,
    error_statespace,
    frequency_response,
)
from formtrack.analysis.discrete import discrete_transfer
from formtrack.closedloop import closed_loop
from formtrack.errors import FormtrackError
from formtrack.formation import Formation
from formtrack.laws import Law

control = pytest.importorskip("control")

K, KM, TAU = 1.7, 0.6, 0.3


def _law(name, vel):
    return Law(name, vel, K, KM, TAU if vel == "approximate" else None)


F5 = Formation.chain(np.random.default_rng(5).normal(size=(4, 2)))


@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("gamma2", "exact"), ("none", "exact")])  # fmt: skip
def test_closed_loop_statespace_signals_and_matrices(name, vel):
    law = _law(name, vel)
    sys_ = closed_loop_statespace(F5, law)
    loop, dyn = closed_loop(F5, law), error_dynamics(F5, law)
    assert sys_.input_labels == ["m", "dm/dt", "d2m/dt2"]
    assert sys_.output_labels == list(dyn.labels)
    assert sys_.state_labels == list(loop.labels)
    if (name, vel) == ("gamma2", "approximate"):
        assert sys_.state_labels == [
            "z1",
            "z2",
            "z3",
            "z4",
            "z5",
            "eta2",
            "eta3",
            "eta4",
            "eta5",
            "eta_m",
        ]
        assert sys_.output_labels[-5:] == ["delta2", "delta3", "delta4", "delta5", "delta6"]
    if (name, vel) == ("gamma1", "approximate"):
        assert sys_.state_labels[-1] == "eta_m" and len(sys_.state_labels) == 6
    np.testing.assert_array_equal(sys_.A, loop.A)
    np.testing.assert_array_equal(sys_.B, loop.B)
    assert sys_.isctime()
    # the frequency response python-control computes is ours (m input, every output)
    w = np.array([0.05, 0.37, 4.0])
    ours = frequency_response(F5, law, w).gains
    for j, wj in enumerate(w):
        H = sys_(1j * wj)  # (outputs, inputs)
        jet = np.array([1.0, 1j * wj, -(wj**2)])
        np.testing.assert_allclose(H @ jet, ours[:, j], atol=1e-11)
    # named sub-systems
    sub = sys_["e1", "d2m/dt2"]
    assert sub.input_labels == ["d2m/dt2"] and sub.output_labels == ["e1"]


def test_error_statespace():
    law = _law("gamma2", "approximate")
    sys_ = error_statespace(F5, law)
    dyn = error_dynamics(F5, law)
    assert sys_.output_labels == list(dyn.labels)
    assert sys_.state_labels == [f"x_{s}" for s in dyn.labels]
    np.testing.assert_array_equal(sys_.A, dyn.E)
    np.testing.assert_allclose(np.poly(sys_.poles()), np.poly(np.linalg.eigvals(dyn.E)), atol=1e-9)
    assert np.all(sys_.poles().real < 0)


def test_discrete_statespace_is_the_sampled_loop():
    law, dt = _law("gamma2", "approximate"), 0.05
    sys_ = closed_loop_statespace(F5, law, dt=dt)
    d = discrete_loop(F5, law, dt)
    assert sys_.dt == dt and sys_.isdtime()
    np.testing.assert_array_equal(sys_.A, d.Phi)
    np.testing.assert_array_equal(sys_.B, d.Gamma)
    w = 0.37
    H = sys_(np.exp(1j * w * dt)) @ np.array([1.0, 1j * w, -(w**2)])
    np.testing.assert_allclose(H, discrete_transfer(d, [w])[:, 0], atol=1e-11)


def test_missing_python_control_is_a_friendly_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # "import control" raises ImportError
    with pytest.raises(
        FormtrackError, match=r"python-control is needed for .*formtrack\[analysis\]"
    ):
        closed_loop_statespace(F5, _law("gamma1", "exact"))
