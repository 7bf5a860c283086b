"""The permutation-invariant set encoder (``--extractor set``): invariance, padding, training."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from gymnasium import spaces  # noqa: E402

from agents.nets import SetEncoder, set_standardizer  # noqa: E402
from tdoa_env import ScenarioConfig, TdoaSwarmEnv  # noqa: E402
from tdoa_env.envs import interface as api  # noqa: E402

torch.set_num_threads(1)
CFG = ScenarioConfig()
R = api.relative_dim(CFG)
K, N = CFG.n_select, api.RELATIVE_NEIGHBOURS


def _encoder(seed: int, standardised: bool) -> SetEncoder:
    torch.manual_seed(seed)
    enc = SetEncoder(spaces.Box(-10.0, 10.0, (R,), np.float32), width=16)
    if standardised:  # statistics of real observations: every slot its own mean and std
        env = TdoaSwarmEnv(observation="relative")
        env.reset(seed=seed)
        rows = [env.step(env.action_space.sample())[0] for _ in range(5)]

        class P(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.enc = enc

        set_standardizer(P(), np.concatenate(rows))
    return enc


def _observation(rng: np.random.Generator, real: int) -> np.ndarray:
    x = rng.normal(size=R).astype(np.float32)
    nb = x[16 + 8 * K:].reshape(N, 5)
    nb[:, 4] = 0.0
    nb[:real, 4] = 1.0
    nb[real:] = 0.0  # padding rows are zeros, as the envs write them
    return x


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), real=st.integers(0, N), standardised=st.booleans(), data=st.data())
def test_reordering_members_or_neighbours_leaves_the_features_unchanged(seed, real, standardised, data):
    rng = np.random.default_rng(seed)
    enc = _encoder(seed % 7, standardised)
    x = _observation(rng, real)
    pm = data.draw(st.permutations(range(K)))
    pn = data.draw(st.permutations(range(N)))
    y = x.copy()
    y[16:16 + 8 * K] = x[16:16 + 8 * K].reshape(K, 8)[list(pm)].reshape(-1)
    y[16 + 8 * K:] = x[16 + 8 * K:].reshape(N, 5)[list(pn)].reshape(-1)
    with torch.no_grad():
        fx, fy = enc(torch.as_tensor(x[None])), enc(torch.as_tensor(y[None]))
    torch.testing.assert_close(fx, fy, rtol=1e-5, atol=1e-5)


def test_the_features_do_see_each_part_of_the_observation():
    """Invariance is not blindness: changing the own, a member's or a real neighbour's row moves them."""
    rng = np.random.default_rng(0)
    enc = _encoder(0, False)
    x = _observation(rng, 3)
    base = enc(torch.as_tensor(x[None])).detach()
    for index in (0, 16 + 8 + 2, 16 + 8 * K + 5 + 1):
        y = x.copy()
        y[index] += 1.0
        assert not torch.allclose(enc(torch.as_tensor(y[None])).detach(), base)
    pad = x.copy()
    pad[16 + 8 * K + 5 * 4:16 + 8 * K + 5 * 4 + 4] += 3.0  # a padding row's content (flag 0) is ignored
    torch.testing.assert_close(enc(torch.as_tensor(pad[None])).detach(), base)


def test_a_batch_gives_each_row_what_it_gives_alone():
    rng = np.random.default_rng(1)
    enc = _encoder(1, True)
    xs = np.stack([_observation(rng, r) for r in (0, 2, N)])
    with torch.no_grad():
        whole = enc(torch.as_tensor(xs))
        alone = torch.cat([enc(torch.as_tensor(x[None])) for x in xs])
    torch.testing.assert_close(whole, alone, rtol=1e-6, atol=1e-6)


def test_another_layout_is_refused_with_the_flags_that_train_the_encoder():
    with pytest.raises(ValueError, match="--observation relative"):
        SetEncoder(spaces.Box(-10.0, 10.0, (api.observation_dim(CFG),), np.float32))
    from agents.train import TrainConfig

    with pytest.raises(ValueError, match="--extractor set"):
        TrainConfig(algo="ppo", env="central", extractor="set")
    with pytest.raises(ValueError, match="--extractor set"):
        TrainConfig(algo="ppo", env="parallel", observation="local", extractor="set")


def test_dagger_trains_the_encoder_and_evaluate_flies_it(tmp_path):
    from agents.policy import ModelPolicy
    from agents.train import TrainConfig, train
    from baselines.rollout import fly

    tiny = ScenarioConfig(n_uavs=8, duration=300.0)
    path = tmp_path / "tiny.toml"
    tiny.to_toml(path)
    cfg = TrainConfig(algo="bc", expert="greedy-gradient", env="parallel", observation="relative", timesteps=10,
                      n_copies=2, out=str(tmp_path), epochs=2, batch_size=50, net_arch=(16,), progress_bar=False,
                      scenario=str(path), eval_runs=1, extractor="set")
    model = train(cfg)
    assert model.parent.name == "bc-greedy-gradient-set-parallel-relative-seed0"
    policy = ModelPolicy(model)
    assert isinstance(policy.model.policy.features_extractor, SetEncoder)
    std = policy.model.policy.features_extractor.std
    assert not torch.all(std == 1.0)  # set from the demonstrations (identity until then)
    ep = fly(policy, ScenarioConfig(n_uavs=12, duration=300.0), [3])[0]  # another swarm size
    assert np.isfinite(ep["gdop"]).all()
