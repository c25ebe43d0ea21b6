"""Marquardt's damped step shared by ``core.bundle.adjust`` and ``adjust_schur``: which trial
steps it accepts, and how lambda moves."""
import numpy as np

from core.bundle import _damped_step, _nielsen_damping


def _trials(outcomes):
    # A trial per lambda tried, in order: "singular", "worse", "behind", "zero focal" or "good".
    tried = []

    def trial(lam):
        tried.append(lam)
        outcome = outcomes[len(tried) - 1]
        if outcome == "singular":
            raise np.linalg.LinAlgError("singular")
        cost = {"worse": 11.0}.get(outcome, 9.0)
        z = np.array([1.0, -1.0 if outcome == "behind" else 1.0])
        f = np.array([0.0 if outcome == "zero focal" else 800.0])
        return ("state", lam), cost, 1.5, z, f

    return trial, tried


def test_rejected_steps_raise_lambda_by_a_growing_factor_until_one_is_accepted():
    trial, tried = _trials(["singular", "worse", "behind", "zero focal", "good"])
    state, cost, predicted, lam = _damped_step(trial, 10.0, 1e-3, 2.0)
    # nu doubles after every rejection: lambda x2, x4, x8, x16
    assert np.allclose(tried, [1e-3, 2e-3, 8e-3, 6.4e-2, 1.024])
    assert (state, cost, predicted, lam) == (("state", 1.024), 9.0, 1.5, 1.024)


def test_no_step_below_the_cost_before_lambda_reaches_1e16_is_none():
    trial, tried = _trials(["worse"] * 200)
    assert _damped_step(trial, 10.0, 1e-3, 2.0) is None
    assert tried[-1] < 1e16 <= tried[-1] * 2.0 ** len(tried)


def test_an_equal_cost_is_accepted():
    trial, _ = _trials(["good"])
    assert _damped_step(trial, 9.0, 1e-3, 2.0)[1] == 9.0


def test_nielsen_damping_shrinks_lambda_at_most_threefold_and_grows_it_when_the_model_was_poor():
    assert np.isclose(_nielsen_damping(3.0, 1.0, 1.0), 1.0)          # rho = 1: lambda / 3
    assert np.isclose(_nielsen_damping(3.0, 0.5, 1.0), 3.0)          # rho = 1/2: unchanged
    assert np.isclose(_nielsen_damping(3.0, 0.0, 1.0), 6.0)          # rho = 0: lambda x 2
    assert np.isclose(_nielsen_damping(3.0, 1.0, 0.0), 6.0)          # no predicted decrease: as rho = 0
    assert _nielsen_damping(1e-15, 1.0, 1.0) == 1e-15                # never below 1e-15
