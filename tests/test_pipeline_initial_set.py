"""The refined model's initial set: the paper's when it fits the model's domain, else scaled toward hover into it."""

from __future__ import annotations

import numpy as np
import pytest

from ident.pwa.baselines import fit_arx
from ident.pwa.rates import RATE_REGRESSORS
from quadid.pipeline.initial_set import SPARE, initial_set_for
from reach.spec import parse_intervals

PAPER = "p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9"


def _model(rate_range: list[tuple[float, float]]):
    """A one-mode rate model whose domain box spans ``rate_range`` in p, q, r."""
    rng = np.random.default_rng(0)
    n = 400
    rates = np.column_stack([rng.uniform(lo, hi, n) for lo, hi in rate_range])
    rates[:2] = np.array(rate_range).T          # the box's corners are in the data
    X = np.hstack([rates, 1e-4 * rng.standard_normal((n, 3))])
    return fit_arx(X, 0.9 * rates, RATE_REGRESSORS)


def test_the_papers_set_is_kept_when_it_fits():
    chosen = initial_set_for(_model([(-2, 2), (-2, 2), (-2, 2)]), PAPER)
    assert chosen.x0 == PAPER and chosen.scale == 1.0 and "paper" in chosen.source


def test_a_set_outside_the_domain_is_scaled_toward_hover_into_it():
    domain = [(-1.5, 1.5), (-1.0, 1.0), (-3.4, 0.3)]     # the jana flights: yaw rates up to 0.29 rad/s
    chosen = initial_set_for(_model(domain), PAPER)
    assert chosen.scale == pytest.approx((1 - SPARE) * 0.3 / 0.9)
    given, scaled = parse_intervals(PAPER), parse_intervals(chosen.x0)
    for name, (lo, hi) in zip("pqr", domain):
        a, b = scaled[name]
        assert lo < a <= b < hi                            # inside the domain ...
        assert (a, b) == pytest.approx(tuple(chosen.scale * v for v in given[name]), rel=1e-6)  # ... the paper's shape
    assert scaled["r"][1] <= (1 - SPARE) * 0.3 + 1e-12
    assert "derived from the identified model's domain" in chosen.source and "0.267" in chosen.source


def test_the_commanded_torques_are_brought_inside_too():
    """The loops start with their torques at the initial command: a yaw command below every logged yaw torque
    (as on jana) scales the set until it is inside, with the spare."""
    model = _model([(-2, 2), (-2, 2), (-2, 2)])
    j = model.regressors.index("tau_psi")
    lo, hi = model.domain_lo[j], model.domain_hi[j]
    K = np.diag([-2.5e-4, -2.5e-4, -5.5e-4])             # tau = -K_f y, the paper's gains' size
    offset = np.array([0.0, 0.0, 0.2 * lo])
    chosen = initial_set_for(model, PAPER, commands=[(K, offset)])
    scaled = parse_intervals(chosen.x0)
    yaw = [offset[2] + K[2, 2] * v for v in scaled["r"]]
    assert min(yaw) == pytest.approx(offset[2] + (1 - SPARE) * (lo - offset[2]), rel=1e-9)   # the binding edge
    assert lo < min(yaw) <= max(yaw) < hi and 0 < chosen.scale < 1
    assert initial_set_for(model, PAPER, commands=[(0 * K, offset)]).x0 == PAPER  # no command: the paper's set
