"""The paper comparison does not move under refactoring: the per-step errors of
``tdoa-swarm compare --runs 2 --seed 0 --methods fixed,greedy-gradient,screening,fixed-optimised,reselect``
(each episode as ``harness.run_episode`` flies it for compare) equal the recorded ones.

``tests/data/golden_compare.json`` was recorded before the architecture change (after the
reliability fixes, whose refined Chan-Ho fix changed the acquisition at reset), and re-recorded
once since, for the Newton refinement of nearly coplanar 4-receiver fixes (a change of maths;
its commit says what moved). A change that is meant to move these numbers re-records them, in
its own commit, saying why; a refactoring never does.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from baselines import harness
from tdoa_env import ScenarioConfig

GOLDEN = json.loads((Path(__file__).parent / "data" / "golden_compare.json").read_text())


# screening's paper episodes take ~60 s: the slow suite replays them, the default suite the rest
@pytest.mark.parametrize("method", [pytest.param(m, marks=pytest.mark.slow) if m == "screening" else m
                                    for m in sorted(GOLDEN["methods"])])
def test_paper_comparison_per_step_errors_unchanged(method):
    for seed, expected in GOLDEN["methods"][method].items():
        episode = harness.run_episode(method, ScenarioConfig(), int(seed))
        for key in ("error", "track_error", "gdop"):
            want = np.array([np.nan if v is None else v for v in expected[key]])
            np.testing.assert_allclose(episode[key], want, rtol=1e-6, atol=0, equal_nan=True,
                                       err_msg=f"{method}, seed {seed}, {key}")


# ---------------------------------------------------------------------------- the v0 ids
def test_v0_ids_replay_their_recorded_episodes():
    """Every v0 id's episode (Gymnasium and PettingZoo) equals the one recorded before v1 existed."""
    from golden_v0 import PATH, episode, v0_ids

    recorded = json.loads(PATH.read_text())
    assert sorted(recorded) == v0_ids()
    for env_id in v0_ids():
        assert episode(env_id) == recorded[env_id], env_id
