"""The safety shield (baselines.shield): the references keep the constraints the benchmark
costs, changing as little as they must."""

import numpy as np
import pytest

from baselines import harness
from baselines.heuristics import RandomPolicy
from baselines.shield import Shielded, relay_actions, shield_actions
from tdoa_env import ScenarioConfig, TdoaSwarmEnv


@pytest.mark.parametrize("preset, method", [("relay", "greedy-gradient"), ("no-fly-wall", "substitute"),
                                            ("no-fly", "greedy-gradient")])
def test_shielded_references_keep_every_constraint_the_plain_ones_break(preset, method):
    cfg = ScenarioConfig.from_spec(preset)
    plain = harness.run_episode(method, cfg, 10_000)
    safe = harness.run_episode(f"{method}-safe", cfg, 10_000)
    assert plain["cost"].sum() > 0  # the task binds this method
    assert safe["cost"].sum() == 0
    assert np.nanmean(safe["error"]) < 1.2 * np.nanmean(plain["error"])  # and it still localises


def test_a_safe_command_passes_the_shield_unchanged():
    cfg = ScenarioConfig()
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=3)
    view = env.swarm_view()
    act = np.random.default_rng(0).uniform(-1, 1, (cfg.n_uavs, 3))
    # the paper's start: 20 UAVs in a 20 x 100 km box, no zones, 50 km range: every command safe
    np.testing.assert_array_equal(shield_actions(cfg, view, act, 0), act)
    free = np.ones(cfg.n_uavs, dtype=bool)
    np.testing.assert_array_equal(relay_actions(cfg, view, act, free, 0), act)


def test_a_uav_heading_into_a_zone_turns_and_a_lonely_member_gets_a_relay():
    cfg = ScenarioConfig(n_uavs=5, no_fly_zones=((0.0, 12_000.0, 3_000.0),), comm_range=20_000.0)
    env = TdoaSwarmEnv(cfg)
    pos = np.array([[0.0, 8_600.0, 5000.0], [0.0, 0.0, 5000.0], [0.0, 5_000.0, 5000.0],
                    [19_000.0, 100_000.0, 5000.0], [19_000.0, 82_500.0, 5000.0]])
    env.reset(seed=0, options={"uav_positions": pos})
    view = env.swarm_view()
    straight = np.zeros((5, 3))
    straight[0] = [1.0, 0.0, 0.0]
    # UAV 0 at 3.4 km south of a 3 km zone; its heading is random: point it north into the zone
    view.uav_heading[0, 0] = np.pi / 2
    view.uav_speed[0, 0] = cfg.v_max
    out = shield_actions(cfg, view, straight, 0)
    assert not np.array_equal(out[0], straight[0])
    nxt = view.uav_pos[0, 0, :2] + cfg.dt * cfg.v_max * np.array([np.cos(view.uav_heading[0, 0] + out[0, 1]
                                                                              * cfg.dtheta_max),
                                                                     np.sin(view.uav_heading[0, 0] + out[0, 1]
                                                                            * cfg.dtheta_max)])
    assert np.hypot(*(nxt - [0.0, 12_000.0])) >= 3_000.0
    # UAV 3 (a member) is 17.5 km from UAV 4, beyond 0.8 of the range: UAV 4 (free) flies to it
    # as a relay; members' commands never change
    free = np.array([False, True, True, False, True])
    relayed = relay_actions(cfg, view, np.zeros((5, 3)), free, 0)
    assert not np.array_equal(relayed[4], np.zeros(3))
    np.testing.assert_array_equal(relayed[~free], np.zeros((2, 3)))
    turn = relayed[4, 1] * cfg.dtheta_max + view.uav_heading[0, 4]
    assert np.sin(turn) > 0  # towards UAV 3, north


def test_shielded_keeps_the_policys_name_selection_and_bids():
    cfg = ScenarioConfig()
    s = Shielded(RandomPolicy())
    assert s.name == "random-safe" and s.selection == "best"
    planner = harness.make_policy("screening+-safe")
    assert planner.selection == "action" and planner.name == "screening+-safe"
    with pytest.raises(ValueError, match="policy must be a Policy"):
        Shielded(object())
    with pytest.raises(ValueError, match="hard_margin"):
        Shielded(RandomPolicy(), hard_margin=1.5)
    env = TdoaSwarmEnv(cfg, selection="action")
    env.reset(seed=1)
    inner = harness.make_policy("screening+")
    inner.reset(cfg, env.subset_table, np.random.default_rng(0))
    wrapped = Shielded(harness.make_policy("screening+"))
    wrapped.reset(cfg, env.subset_table, np.random.default_rng(0))
    a, b = inner.act(env.swarm_view()), wrapped.act(env.swarm_view())
    np.testing.assert_array_equal(a[..., 3], b[..., 3])  # the bids (the set choice) are the policy's
