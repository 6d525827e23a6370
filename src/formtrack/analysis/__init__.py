"""What the theory predicts: matrices, spectra, steady states, bounds, string and sampled-data
stability of the formation-tracking loops (one axis; the planar loop is ``M ⊗ I_2``).

* :mod:`~formtrack.analysis.errors`: the error dynamics of eqs. (9), (10), (23)-(26), sparse,
  and their resolvent ``(s I - E)^-1`` by forward substitution;
* :mod:`~formtrack.analysis.tree`: depths and ancestors in the formation tree;
* :mod:`~formtrack.analysis.links`: the one filter of every link below the leader's children,
  and the responses of chains of any length;
* :mod:`~formtrack.analysis.spectrum`: the spectrum in closed form, Jordan blocks, Hurwitz;
* :mod:`~formtrack.analysis.frequency`: frequency responses, steady states on periodic paths;
* :mod:`~formtrack.analysis.bounds`: the bound (27) and ultimate bounds of every error;
* :mod:`~formtrack.analysis.string_stability`: error growth down the chain over frequency;
* :mod:`~formtrack.analysis.discrete`: the sampled-data loop, its stability limit and maps;
* :mod:`~formtrack.analysis.statespace`: python-control ``StateSpace`` systems (optional);
* :mod:`~formtrack.analysis.report`: :func:`analyze` (``formtrack analyze``) and the
  prediction-versus-simulation table.

The closed loops themselves (state ``[z, eta.., eta_m]``) are
:func:`formtrack.closedloop.closed_loop`.
"""

from formtrack.analysis.bounds import delta_bound, path_extremes, ultimate_bounds
from formtrack.analysis.discrete import (
    DiscreteLoop,
    discrete_loop,
    discrete_spectrum,
    max_stable_dt,
    max_stable_dt_bisection,
    sampled_circle_amplitudes,
    sampled_response,
    sampled_transfer,
    spectral_radius,
    spectral_radius_numerical,
    stability_map,
)
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.analysis.frequency import (
    Amplitudes,
    FrequencyResponse,
    SteadyState,
    circle_amplitudes,
    frequency_response,
    leader_delta_amplitude,
    steady_state,
)
from formtrack.analysis.links import ChainResponse, chain_response, link_transfer
from formtrack.analysis.report import analyze, prediction_table, simulated_quantities
from formtrack.analysis.spectrum import (
    Mode,
    characteristic_polynomial,
    characteristic_polynomial_factors,
    characteristic_polynomial_finite,
    closed_form_eigenvalues,
    closed_form_spectrum,
    decay_envelope,
    is_hurwitz,
    jordan_blocks,
    numerical_eigenvalues,
)
from formtrack.analysis.statespace import closed_loop_statespace, error_statespace
from formtrack.analysis.string_stability import ChainGains, chain_gains, gamma2_link_gain

__all__ = [
    "Amplitudes",
    "ChainGains",
    "ChainResponse",
    "DiscreteLoop",
    "ErrorDynamics",
    "FrequencyResponse",
    "Mode",
    "SteadyState",
    "analyze",
    "chain_gains",
    "chain_response",
    "characteristic_polynomial",
    "characteristic_polynomial_factors",
    "characteristic_polynomial_finite",
    "circle_amplitudes",
    "closed_form_eigenvalues",
    "closed_form_spectrum",
    "closed_loop_statespace",
    "decay_envelope",
    "delta_bound",
    "discrete_loop",
    "discrete_spectrum",
    "error_dynamics",
    "error_statespace",
    "frequency_response",
    "gamma2_link_gain",
    "is_hurwitz",
    "jordan_blocks",
    "leader_delta_amplitude",
    "link_transfer",
    "max_stable_dt",
    "max_stable_dt_bisection",
    "numerical_eigenvalues",
    "path_extremes",
    "prediction_table",
    "sampled_circle_amplitudes",
    "sampled_response",
    "sampled_transfer",
    "simulated_quantities",
    "spectral_radius",
    "spectral_radius_numerical",
    "stability_map",
    "steady_state",
    "ultimate_bounds",
]
