"""What a newcomer meets first: the CLI's manners, "did you mean", the PettingZoo names, the
core install without matplotlib."""

import argparse
import json

import pytest

import tdoa_env
from agents.cli import build_parser, main
from tdoa_env import ScenarioConfig


def test_version_and_help_name_the_program_plainly(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"tdoa-swarm {tdoa_env.__version__}"
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and out.count("tdoa-swarm: compare policies") == 1


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


@pytest.mark.parametrize("command", ["compare", "train", "evaluate", "benchmark"])
def test_every_flag_has_help_and_shows_its_default(command, capsys):
    sub = dict(_subparsers(build_parser()))[command]
    for action in sub._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{command} {action.option_strings[0]} has no help"
    formatter = sub._get_formatter()
    for action in sub._actions:
        if (action.option_strings and action.default not in (None, argparse.SUPPRESS) and action.default is not False
                and action.help):
            shown = formatter._expand_help(action)
            assert "default" in shown, f"{command} {action.option_strings[0]}: its default is not shown: {shown}"
    sub.format_help()  # every help string formats


@pytest.mark.parametrize("argv, hint", [
    (["compare", "--methods", "screning", "--runs", "1"], "did you mean 'screening'?"),
    (["compare", "--scenario", "paperr", "--runs", "1"], "did you mean the preset 'paper'?"),
    (["benchmark", "--variants", "no-fyl", "--learned", "none"], "did you mean 'no-fly'?"),
    (["benchmark", "--variants", "tdoa_env/TdoaSwarmRelay-v0", "--learned", "none"], "v1"),
])
def test_misspelt_names_get_a_did_you_mean(tmp_path, capsys, argv, hint):
    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert hint in err and err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_a_misspelt_toml_key_and_task_id_get_a_did_you_mean(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text("n_uav = 8\n")
    assert main(["compare", "--scenario", str(toml), "--runs", "1", "--out", str(tmp_path / "o")]) == 2
    assert "did you mean 'n_uavs'?" in capsys.readouterr().err
    with pytest.raises(ValueError, match="did you mean 'max_misses'"):
        ScenarioConfig.from_dict({"tracker": {"max_miss": 3}})
    with pytest.raises(ValueError, match=r"did you mean 'tdoa_env/TdoaSwarmPartial-v1'\?"):
        tdoa_env.task("tdoa_env/TdoaSwarmPartil-v1")
    with pytest.raises(ValueError, match="did you mean 'no-fly'"):
        tdoa_env.task("no-fyl")


def test_train_accepts_every_selection_the_env_accepts():
    from tdoa_env.envs.interface import SELECTION_MODES

    sub = dict(_subparsers(build_parser()))["train"]
    choices = next(a.choices for a in sub._actions if "--selection" in a.option_strings)
    assert list(choices) == list(SELECTION_MODES) and "fixed" in choices


def test_every_pettingzoo_id_has_its_own_metadata_name():
    import pettingzoo

    names = {}
    for env_id, spec in tdoa_env.TASKS.items():
        par = pettingzoo.make("parallel", env_id)
        aec = pettingzoo.make("aec", env_id)
        assert par.metadata["name"] == aec.metadata["name"] == spec.pettingzoo_name
        names[env_id] = spec.pettingzoo_name
    assert len(set(names.values())) == len(names)
    assert names["tdoa_env/TdoaSwarm-v0"] == "tdoa_swarm_v0"
    assert names["tdoa_env/TdoaSwarmNoFlyWall-v1"] == "tdoa_swarm_no_fly_wall_v1"
    assert tdoa_env.parallel_env().metadata["name"] == "tdoa_swarm_v0"  # the class default: the paper's v0 task


def test_compare_without_matplotlib_writes_the_tables_and_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    from baselines import report

    monkeypatch.setattr(report, "has_matplotlib", lambda: False)
    out = tmp_path / "o"
    assert main(["compare", "--methods", "greedy-gradient", "--runs", "1", "--workers", "1", "--quiet",
                 "--scenario", str(_small(tmp_path)), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "results.json", "results.md"]
    assert json.loads((out / "results.json").read_text())["methods"]["greedy-gradient"]["mean_error_m"] > 0
    lines = [ln for ln in err.splitlines() if "plots skipped" in ln]
    assert len(lines) == 1 and "pip install 'tdoa-swarm[plots]'" in lines[0]


def _small(tmp_path):
    toml = tmp_path / "small.toml"
    toml.write_text("n_uavs = 8\nduration = 600.0\n")
    return toml


def test_an_action_of_the_other_selections_width_says_which_selection_takes_it():
    import numpy as np

    from tdoa_env import TdoaSwarmEnv, TdoaSwarmVectorEnv

    cfg = ScenarioConfig(n_uavs=6)
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"got \(6, 4\) \(a 4th entry per UAV is a set bid: make the env with "
                                         r"selection='action'"):
        env.step(np.zeros((6, 4)))
    bidding = TdoaSwarmEnv(cfg, selection="action")
    bidding.reset(seed=0)
    with pytest.raises(ValueError, match="this env has selection='action'"):
        bidding.step(np.zeros((6, 3)))
    par = tdoa_env.parallel_env(config=cfg)
    par.reset(seed=0)
    with pytest.raises(ValueError, match="set bid"):
        par.step({a: np.zeros(4) for a in par.agents})
    vec = TdoaSwarmVectorEnv(2, cfg)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="set bid"):
        vec.step(np.zeros((2, 6, 4)))
    with pytest.raises(ValueError, match=r"must have shape \(6, 3\), got \(6, 2\)$"):  # no hint where none helps
        env.step(np.zeros((6, 2)))


def test_the_width_hint_reads_the_v1_ids_flat_actions_too():
    import gymnasium as gym
    import numpy as np

    env = gym.make("tdoa_env/TdoaSwarm-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"got \(80,\) \(a 4th entry per UAV is a set bid"):
        env.step(np.zeros(80))
    bids = gym.make("tdoa_env/TdoaSwarmPartial-v1")
    bids.reset(seed=0)
    with pytest.raises(ValueError, match="this env has selection='action'"):
        bids.step(np.zeros(60))
    vec = gym.make_vec("tdoa_env/TdoaSwarm-v1", num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="set bid"):
        vec.step(np.zeros((2, 80)))


def test_lower_bound_is_named_a_bound_not_misspelt():
    from baselines import harness

    with pytest.raises(ValueError, match="'lower-bound' is a bound, not a policy") as err:
        harness.make_policy("lower-bound")
    assert "did you mean" not in str(err.value)
