"""The partially observed task: the local observation (size independent of M, nothing of a UAV
beyond comm_range), its invariances, batching, the bids of selection="action", and training and
evaluating a bidding policy."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test
from test_learning import _moved, _view, assert_rows_as_alone

import tdoa_env
from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TdoaSwarmParallelEnv
from tdoa_env.envs import interface as api

TINY = ScenarioConfig(duration=300.0, comm_range=20_000.0)
VALID = [16 + 7 * n + 6 for n in range(api.LOCAL_NEIGHBOURS)]


@pytest.mark.parametrize("m", [4, 5, 8, 20, 40, 100])
def test_local_observation_has_the_same_size_at_every_swarm_size(m):
    box = (0.0, 20_000.0, 0.0, 100_000.0) if m <= 40 else (0.0, 50_000.0, 0.0, 120_000.0)
    cfg = ScenarioConfig(n_uavs=m, duration=300.0, start_area=box, comm_range=20_000.0)
    x = api.local_features(cfg, _view(cfg))
    assert x.shape == (1, m, api.local_dim(cfg)) == (1, m, 58)
    assert TdoaSwarmParallelEnv(cfg, observation="local").observation_space("uav_0").shape == (58,)
    assert np.isfinite(x).all()
    assert (x[0][:, VALID].sum(-1) <= min(m - 1, api.LOCAL_NEIGHBOURS)).all()


def _placed(cfg, positions, seed=0):
    """A view of one episode whose UAVs start at ``positions`` (M, 3)."""
    b = api.EpisodeBatch(cfg, 1, "best")
    b.seed(0, seed)
    b.reset(np.array([0]), {"uav_positions": np.asarray(positions, float)})
    return b.view()


def test_local_observation_holds_no_uav_beyond_comm_range():
    cfg = replace(TINY, n_uavs=8)
    # UAV 0 at the origin; 1..3 within 20 km of it, 4..7 beyond (21 km to 90 km)
    pos = np.array([[0, 0, 5e3], [5e3, 0, 5e3], [0, 12e3, 6e3], [-19.9e3, 0, 5e3], [21e3, 0, 5e3],
                    [0, -30e3, 5e3], [60e3, 60e3, 5e3], [90e3, 0, 5e3]])
    view = _placed(cfg, pos)
    x = api.local_features(cfg, view)[0]
    assert x[0, VALID].tolist() == [1, 1, 1, 0, 0, 0]  # exactly the three within range
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    for i in range(cfg.n_uavs):
        assert x[i, VALID].sum() == min(api.LOCAL_NEIGHBOURS, int((d[i] <= cfg.comm_range).sum()))
    # moving the far UAVs anywhere else beyond range leaves UAV 0's observation as it was: the
    # function reads no state of theirs (the broadcast part, the estimate and the set's GDOP, is
    # the view's own and is held fixed here; through it a far set member does count, by design)
    far = pos.copy()
    far[4:, :2] = [[40e3, -40e3], [-80e3, 10e3], [25e3, 5e3], [0, 150e3]]
    moved = replace(view, uav_pos=np.asarray(far)[None])
    y = api.local_features(cfg, moved)[0]
    np.testing.assert_array_equal(x[0], y[0])
    # ... and one of them moved into range is seen
    near = far.copy()
    near[7, :2] = [10e3, 10e3]
    z = api.local_features(cfg, replace(view, uav_pos=near[None]))[0]
    assert z[0, VALID].sum() == 4


@settings(max_examples=25)
@given(angle=st.floats(-np.pi, np.pi), dx=st.floats(-1e5, 1e5), dy=st.floats(-1e5, 1e5),
       seed=st.integers(0, 20))
def test_local_observation_is_invariant_under_rotation_and_translation(angle, dx, dy, seed):
    view = _view(TINY, seed)
    a = api.local_features(TINY, view)
    b = api.local_features(TINY, _moved(view, angle, (dx, dy)))
    # positions ~1e5 m: rounding of the rotated coordinates is ~1e-11 m in the symlog's units;
    # a neighbour exactly at comm_range could flip, none is within 1 mm of it in these episodes
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_local_observation_mixed_batch_gives_each_row_what_it_gives_alone():
    assert_rows_as_alone(api.local_features, TINY, [_view(TINY, s) for s in (1, 2, 3)] + [_view(TINY, 9, steps=0)])


def test_local_observation_shares_the_relative_ego_block():
    view = _view(TINY, 5)
    np.testing.assert_array_equal(api.local_features(TINY, view)[..., :16], api.relative_features(TINY, view)[..., :16])


def test_the_partial_variant_is_local_observation_with_bids():
    env = TdoaSwarmParallelEnv(**tdoa_env.VARIANTS["tdoa_env/TdoaSwarmPartial-v0"])
    assert env.config.comm_range == 50_000.0 and env.selection == "action" and env.observation == "local"
    assert env.observation_space("uav_0").shape == (58,) and env.action_space("uav_0").shape == (4,)
    obs, _ = env.reset(seed=2)
    assert env.state().shape == (api.observation_dim(env.config),)  # the centralised view stays
    # the four highest bids form the set
    bids = np.full(20, -1.0)
    bids[[3, 7, 11, 19]] = [0.9, 0.5, 0.7, 0.2]
    actions = {a: np.array([0.0, 0.0, 0.0, bids[i]], np.float32) for i, a in enumerate(env.agents)}
    _, _, _, _, infos = env.step(actions)
    assert sorted(infos["uav_0"]["selected"].tolist()) == [3, 7, 11, 19]
    # every agent's observation is its own row of the central env's (M, L) observation
    single = TdoaSwarmEnv(**tdoa_env.VARIANTS["tdoa_env/TdoaSwarmPartial-v0"])
    o, _ = single.reset(seed=2)
    np.testing.assert_array_equal(o[5], obs["uav_5"])
    parallel_api_test(TdoaSwarmParallelEnv(TINY, observation="local", selection="action"), num_cycles=6)


def test_a_bidding_policy_trains_and_evaluates_with_its_own_bids(tmp_path):
    pytest.importorskip("stable_baselines3")
    from agents.policy import ModelPolicy
    from agents.train import TrainConfig, train
    from baselines import harness

    scen = tmp_path / "tiny.toml"
    TINY.to_toml(scen)
    cfg = TrainConfig(algo="ppo", env="parallel", observation="local", selection="action", timesteps=2000,
                      n_copies=1, n_steps=20, batch_size=100, scenario=str(scen), out=str(tmp_path),
                      progress_bar=False, checkpoint_every=10_000)
    assert cfg.run_name == "ppo-parallel-local-action-seed0"
    path = train(cfg)
    policy = ModelPolicy(path)
    assert policy.selection == "action" and policy.observation == "local"
    ep = harness.run_episode(policy, TINY, seed=3)
    assert np.isfinite(ep["reward"]).all() and ep["reward"].shape == (TINY.n_steps,)
    view = _view(TINY, 1)
    policy.reset(TINY, None, np.random.default_rng(0))
    assert policy.act(view).shape == (1, 20, 4)
    with pytest.raises(ValueError, match="selection"):
        TrainConfig(algo="dagger", expert="substitute", selection="fixed")


def test_the_experts_bids_choose_the_set_that_the_best_selection_takes():
    """The graded bid targets make the env's bid selection fly the expert's episode exactly as
    the "best" selection flies it, in a batch of three (rows as alone)."""
    from agents.imitation import bid_targets
    from baselines.rollout import fly

    bids_seen = []

    def with_bids(t, batch, action):
        motion = np.clip(np.asarray(action)[..., :3], -1.0, 1.0)
        bids = bid_targets(batch.cfg, batch.table, batch.view(), motion)
        bids_seen.append(bids)
        return np.concatenate([motion, bids[..., None]], -1)

    seeds = [4, 5, 6]
    best = fly("greedy-gradient", TINY, seeds, selection="best")
    bid = fly("greedy-gradient", TINY, seeds, selection="action", before=with_bids)
    for a, b in zip(best, bid, strict=True):
        np.testing.assert_array_equal(a["error"], b["error"])
        np.testing.assert_array_equal(a["gdop"], b["gdop"])
    for bids in bids_seen:  # the best set's k members bid 1, everyone else less, all in [-1, 1]
        assert bids.shape == (3, TINY.n_uavs) and (np.abs(bids) <= 1.0).all()
        assert ((bids == 1.0).sum(-1) == TINY.n_select).all()
        assert (np.sort(bids, -1)[:, -TINY.n_select - 1] < 1.0).all()
        assert len(np.unique(bids)) > 2  # graded, not a bare membership


def test_dagger_learns_bids_on_the_partial_task(tmp_path):
    pytest.importorskip("stable_baselines3")
    from agents.cli import main
    from agents.policy import ModelPolicy

    scen = tmp_path / "tiny.toml"
    TINY.to_toml(scen)
    assert main(["train", "--algo", "dagger", "--expert", "greedy-gradient", "--env", "parallel", "--observation",
                 "local", "--selection", "action", "--timesteps", "20", "--rounds", "2", "--n-copies", "2",
                 "--eval-runs", "1", "--scenario", str(scen), "--out", str(tmp_path / "runs")]) == 0
    policy = ModelPolicy(tmp_path / "runs" / "dagger-greedy-gradient-parallel-local-action-seed0" / "model.zip")
    assert policy.selection == "action"
    policy.reset(TINY, None, np.random.default_rng(0))
    assert policy.act(_view(TINY, 1)).shape == (1, 20, 4)
