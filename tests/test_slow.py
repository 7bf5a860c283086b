"""Long checks, excluded from the default run: `make test-slow` (pytest -m slow)."""

import pytest

from baselines import harness
from tdoa_env import ScenarioConfig


@pytest.mark.slow
def test_full_paper_missions_planner_against_fixed_and_greedy():
    res = harness.compare(["screening", "fixed", "greedy-gradient"], ScenarioConfig(), runs=2, seed=0, workers=2,
                          progress=False)
    m = res["methods"]
    assert m["screening"]["mean_error_m"] <= 0.4 * m["fixed"]["mean_error_m"]
    assert m["screening"]["mean_gdop_m"] <= 1.1 * m["greedy-gradient"]["mean_gdop_m"]
    assert m["screening"]["median_decision_s"] < 1.0
