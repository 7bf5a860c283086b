import math

import numpy as np
import pytest

from tdoa_env import ScenarioConfig, TrackerConfig


def test_defaults_are_the_paper_scenario():
    c = ScenarioConfig()
    assert c.n_uavs == 20 and c.n_select == 4
    assert c.start_area == (0.0, 20_000.0, 0.0, 100_000.0)
    assert c.start_altitude == 5_000.0
    assert c.v_max == pytest.approx(30 / 3.6)
    assert c.emitter_waypoints == ((80_000.0, 20_000.0, 0.0), (100_000.0, 100_000.0, 0.0))
    assert c.emitter_speed == pytest.approx(50 / 3.6)
    assert c.dt == 60.0 and c.duration == 6000.0 and c.n_steps == 100
    assert c.sigma_eff == pytest.approx(math.hypot(c.sigma_toa, c.sigma_pos))
    hash(c)


def test_toml_round_trip(tmp_path):
    c = ScenarioConfig(n_uavs=8, noise_model="range", no_fly_zones=((1.0, 2.0, 3.0),), emitter_motion="random",
                       tracker=TrackerConfig(gate=float("inf"), max_misses=5))
    path = tmp_path / "s.toml"
    c.to_toml(path)
    assert ScenarioConfig.from_toml(path) == c
    ScenarioConfig().to_toml(path)
    assert ScenarioConfig.from_toml(path) == ScenarioConfig()


def test_toml_scenario_table_and_partial(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nn_uavs = 10\nsigma_toa = 20\nemitter_waypoints = [[0, 0, 0]]\n')
    c = ScenarioConfig.from_toml(path)
    assert c.n_uavs == 10 and c.sigma_toa == 20.0 and c.emitter_waypoints == ((0.0, 0.0, 0.0),)


@pytest.mark.parametrize(
    "text, match",
    [
        ("bogus = 1", "unknown scenario key 'bogus'"),
        ("n_uavs = 3", "n_uavs"),
        ("n_select = 3", "n_select"),
        ('n_uavs = "twenty"', "n_uavs"),
        ("n_uavs = 20.5", "n_uavs"),
        ("v_min = 10.0\nv_max = 5.0", "v_min"),
        ("sigma_toa = -1.0", "sigma_toa"),
        ("sigma_pos = -1.0", "sigma_pos"),
        ("emitter_waypoints = []", "emitter_waypoints"),
        ("emitter_waypoints = [[1, 2]]", "emitter_waypoints"),
        ('dt = "fast"', "dt"),
        ("dt = 0.0", "dt"),
        ("start_area = [0, 1]", "start_area"),
        ("start_area = [10, 0, 0, 10]", "start_area"),
        ("z_min = 5000.0\nz_max = 100.0", "z_min"),
        ('emitter_motion = "teleport"', "emitter_motion"),
        ('noise_model = "loud"', "noise_model"),
        ("[tracker]\ngate = -1.0", "tracker.gate"),
        ("[tracker]\nfoo = 1.0", "unknown tracker key"),
        ("n_uavs = ", "malformed TOML"),
        ("start_altitude = 20000.0", "start_altitude"),
        ("sigma_toa = 0.0\nsigma_pos = 0.0", "sigma_toa"),
    ],
)
def test_bad_toml_values_are_rejected(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(ValueError, match=match):
        ScenarioConfig.from_toml(path)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_uavs": 3}, "n_uavs"),
        ({"n_select": 2, "n_uavs": 5}, "n_select"),
        ({"v_min": 20.0}, "v_min"),
        ({"sigma_toa": -0.1}, "sigma_toa"),
        ({"emitter_waypoints": ()}, "emitter_waypoints"),
        ({"duration": 10.0}, "duration"),
        ({"tracker": TrackerConfig}, "tracker"),
        ({"min_start_separation": 1e5}, "min_start_separation"),
    ],
)
def test_bad_constructor_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(**kwargs)


# ---------------------------------------------------------------- regressions (hostile sweep)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"noise_range_exponent": 1e6}, "noise_range_exponent"),
        ({"sigma_toa": 1e200}, "sigma_toa"),
        ({"sigma_toa": 1e308, "sigma_pos": 1e308}, "sigma_toa"),
        ({"sigma_toa": 1e-300, "sigma_pos": 0.0}, "sigma_eff"),
        ({"tracker": {"accel_std": math.inf}}, "tracker.accel_std"),
        ({"tracker": {"init_speed_std": math.inf}}, "tracker.init_speed_std"),
        ({"tracker": {"gate": math.nan}}, "tracker.gate"),
        ({"dt": 10**400}, "dt"),
        ({"start_area": (0.0, 1e300, 0.0, 1.0)}, "start_area"),
        ({"emitter_waypoints": ((1e300, 0.0, 0.0),)}, "emitter_waypoints"),
        ({"v_max": 1e300}, "v_max"),
        ({"duration": 1e9, "dt": 1e-3}, "steps"),
        ({"n_uavs": 600}, "C\\(600, 4\\) = 5,346,164,850 sets"),
        ({"n_uavs": 40, "n_select": 20}, "n_uavs=40, n_select=20"),
    ],
)
def test_values_that_would_fail_later_are_refused_up_front(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(**kwargs)


def test_largest_supported_swarm_is_accepted():
    assert ScenarioConfig(n_uavs=69).n_uavs == 69  # 481 MiB of tables: under the 512 MiB limit


def test_tracker_gate_may_be_inf():
    assert TrackerConfig(gate=math.inf).gate == math.inf


@pytest.mark.parametrize(
    "text, match",
    [
        ("n_uavs = 1" + "0" * 400, "n_uavs"),
        ("dt = 1" + "0" * 400, "too large"),
        ("[tracker]\naccel_std = inf", "tracker.accel_std"),
    ],
)
def test_huge_toml_values(tmp_path, text, match):
    path = tmp_path / "huge.toml"
    path.write_text(text + "\n")
    with pytest.raises(ValueError, match=match):
        ScenarioConfig.from_toml(path)


def test_binary_toml_names_the_file(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(ValueError, match="binary.toml"):
        ScenarioConfig.from_toml(path)


def test_every_preset_loads_and_runs():
    from tdoa_env import SCENARIO_PRESETS, TdoaMultiEmitterEnv, TdoaSwarmEnv

    assert ScenarioConfig.from_spec("paper") == ScenarioConfig()
    for name in SCENARIO_PRESETS:
        cfg = ScenarioConfig.from_spec(name)
        assert ScenarioConfig.from_dict(cfg.to_dict()) == cfg
        env = (TdoaMultiEmitterEnv if cfg.n_emitters > 1 else TdoaSwarmEnv)(cfg)
        env.reset(seed=0)
        for _ in range(5):
            *_, info = env.step(np.zeros(env.action_space.shape))
        assert np.isfinite(info["gdop"]).all()
    big = ScenarioConfig.from_spec("swarm100")
    assert big.n_uavs == 100 and big.start_area == (0.0, 50_000.0, 0.0, 120_000.0)


def test_derived_values_are_built_once_per_config_and_are_no_field():
    """ScenarioConfig.derived: one build per config object and key; a replaced config builds its
    own; the memo changes neither equality, hashing, the TOML nor a pickle round trip."""
    import pickle

    cfg = ScenarioConfig()
    calls = []

    def build(c):
        calls.append(c.n_uavs)
        return (c.n_uavs,)

    assert cfg.derived("k", build) == (20,) and cfg.derived("k", build) == (20,) and calls == [20]
    other = cfg.replace(n_uavs=8)
    assert other.derived("k", build) == (8,) and calls == [20, 8]
    assert cfg == ScenarioConfig() and hash(cfg) == hash(ScenarioConfig())
    assert cfg.to_toml_string() == ScenarioConfig().to_toml_string()
    back = pickle.loads(pickle.dumps(cfg))
    assert back == cfg and back.derived("k", build) == (20,)
