"""The trainer registry: one protocol, parameters as dataclasses, the train CLI generated from them.

Adding an algorithm is one module and one registry entry: a trainer registered here (a toy that
writes a model file) appears in ``--algo``, its parameter in the flags, its refusals in the
messages and its run folder in ``runs/``, with no other edit."""

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import pytest

from agents.cli import build_parser, main
from agents.config import TrainConfig, config_from_args, param_owners, resumable_fields
from agents.trainers import TRAINERS, Params, Plan, Trainer, TrainerBase, option, register_trainer


@dataclass(frozen=True)
class ToyParams(Params):
    horizon: int = option(3, "the toy's planning horizon", low=1)
    warm_start: bool = option(False, "start from the previous toy model")
    resumable_knob: int = option(7, "a knob a resume may change", low=0, resumable=True)


class ToyTrainer(TrainerBase):
    """A trainer that trains nothing: it records the steps it was asked for."""

    algo: ClassVar[str] = "toy"
    backend: ClassVar[str] = "sb3"
    params: ClassVar[type[Params]] = ToyParams
    default_timesteps: ClassVar[int] = 12
    description: ClassVar[str] = "(a test's toy)"
    steps: ClassVar[list[str]] = []

    def budget(self, cfg: TrainConfig, n_uavs: int, n_steps: int) -> int:
        return int(cfg.timesteps or 0)

    def rollout(self, cfg: TrainConfig, n_uavs: int) -> int:
        return 1

    def check(self, cfg: TrainConfig, scenario: Any, resume: bool) -> Any:
        self.steps.append("check")
        return None

    def build(self, cfg: TrainConfig, plan: Plan) -> Any:
        self.steps.append("build")
        return {"horizon": cfg.params.horizon}  # type: ignore[attr-defined]

    def learn(self, cfg: TrainConfig, session: Any, resume: bool) -> int:
        self.steps.append("learn")
        return int(cfg.timesteps or 0)

    def save(self, cfg: TrainConfig, session: Any, timesteps: int) -> Path:
        self.steps.append("save")
        path = cfg.run_dir / "model.toy"
        path.write_text(json.dumps(session | {"timesteps": timesteps}))
        return path


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(TRAINERS, ("sb3", "toy"), None)  # restored (removed) after the test
    del TRAINERS[("sb3", "toy")]
    trainer = register_trainer(ToyTrainer())
    ToyTrainer.steps.clear()
    return trainer


def test_a_registered_trainer_appears_in_the_cli_the_config_and_the_run_folder(toy, tmp_path, capsys):
    assert isinstance(toy, Trainer)
    parser = build_parser()
    train = parser._subparsers._group_actions[0].choices["train"]  # type: ignore[union-attr]
    flags = {a.dest: a for a in train._actions}
    assert "toy" in flags["algo"].choices
    assert "horizon" in flags["horizon"].help and "[toy]" in flags["horizon"].help
    assert flags["warm_start"].const is True and flags["warm_start"].default is None
    assert main(["train", "--algo", "toy", "--horizon", "5", "--out", str(tmp_path), "--scenario", "swarm8"]) == 0
    run = tmp_path / "toy-central-seed0"
    assert ToyTrainer.steps == ["check", "build", "learn", "save"]
    assert json.loads((run / "model.toy").read_text()) == {"horizon": 5, "timesteps": 12}  # its default budget
    saved = json.loads((run / "config.json").read_text())
    assert saved["algo"] == "toy" and saved["horizon"] == 5 and "n_steps" not in saved
    assert "resumable_knob" in resumable_fields()
    # its parameter is refused for the others, and theirs for it, each naming who takes it
    assert main(["train", "--algo", "ppo", "--horizon", "5", "--out", str(tmp_path / "x")]) == 2
    assert "--horizon applies to toy only, not --algo ppo" in capsys.readouterr().err
    assert main(["train", "--algo", "toy", "--n-steps", "5", "--out", str(tmp_path / "x")]) == 2
    assert "--n-steps applies to ppo only, not --algo toy" in capsys.readouterr().err
    assert main(["train", "--algo", "toy", "--num-env-runners", "2", "--out", str(tmp_path / "x")]) == 2
    assert "--num-env-runners is for the RLlib backend (--backend rllib), not --backend sb3" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="horizon must be an int >= 1"):
        TrainConfig(algo="toy", horizon=0)


def test_a_trainer_registered_twice_or_off_protocol_is_refused(toy):
    with pytest.raises(ValueError, match="registered already"):
        register_trainer(ToyTrainer())
    with pytest.raises(ValueError, match="Trainer protocol"):
        register_trainer(object())  # type: ignore[arg-type]

    @dataclass(frozen=True)
    class Clash(Params):
        gamma: float = option(0.9, "a shared field's name")

    @dataclass(frozen=True)
    class Retyped(Params):
        n_steps: float = option(0.5, "another trainer's field, another type")

    for params, message in ((Clash, "shared field"), (Retyped, "another type")):
        bad = type("Bad", (ToyTrainer,), {"algo": "bad", "params": params})
        with pytest.raises(ValueError, match=message):
            register_trainer(bad())
        assert ("sb3", "bad") not in TRAINERS


def test_this_packages_trainers_pass_the_registrys_checks(monkeypatch):
    for key, trainer in list(TRAINERS.items()):
        monkeypatch.delitem(TRAINERS, key)
        assert register_trainer(trainer) is trainer


@pytest.mark.parametrize("key", list(TRAINERS))
def test_every_trainer_declares_its_parameters_and_round_trips_its_config(key):
    backend, algo = key
    trainer = TRAINERS[key]
    extra = {"expert": "greedy-gradient"} if algo in ("bc", "dagger") else {}
    cfg = TrainConfig(algo=algo, backend=backend, env=trainer.envs[-1], **extra)
    assert type(cfg.params) is trainer.params and cfg.timesteps == trainer.default_timesteps
    for f in dataclasses.fields(trainer.params):
        assert f.metadata.get("help"), f"{algo}: {f.name} has no help"
        assert trainer in param_owners(f.name)
    again = TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.run_name == cfg.run_name


def test_an_older_flat_config_with_every_trainers_fields_still_loads():
    """Run folders written before the trainers split kept every field of every algorithm."""
    old = {"algo": "sac", "env": "central", "timesteps": 2000, "seed": 0, "out": "runs", "scenario": "paper",
           "n_copies": 2, "checkpoint_every": 500, "learning_rate": 3e-4, "gamma": 0.95, "n_steps": 50,
           "batch_size": 100, "net_arch": [64, 64], "learning_starts": 300, "log_std_init": None,
           "progress_bar": False, "observation": "slots", "expert": None, "rounds": 8, "epochs": 10,
           "init_from": None, "normalize_obs": False, "eval_every": 0, "eval_runs": 5, "backend": "sb3",
           "num_env_runners": 0, "selection": "best", "central_critic": False, "reward": "penalised"}
    cfg = TrainConfig.from_dict(old)
    assert cfg.params.learning_starts == 300 and cfg.net_arch == (64, 64)  # type: ignore[attr-defined]
    assert cfg.run_name == "sac-central-seed0"


def test_the_cli_fills_the_trainers_own_defaults_and_keeps_what_was_given():
    parser = build_parser()
    args = parser.parse_args(["train", "--algo", "ppo", "--init-from", "m.zip", "--epochs", "5"])
    cfg, explicit = config_from_args(args)
    assert explicit == {"init_from": "m.zip", "epochs": 5, "learning_rate": 5e-5, "batch_size": 2000}
    assert cfg.params.epochs == 5 and cfg.learning_rate == 5e-5  # type: ignore[attr-defined]
    args = parser.parse_args(["train", "--backend", "rllib", "--env", "parallel"])
    cfg, _ = config_from_args(args)
    assert cfg.observation == "relative" and cfg.run_name == "ppo-rllib-parallel-relative-seed0"
    args = parser.parse_args(["train", "--net-arch", "32", "16"])
    assert config_from_args(args)[0].net_arch == (32, 16)
    train = parser._subparsers._group_actions[0].choices["train"]  # type: ignore[union-attr]
    epochs = next(a for a in train._actions if a.dest == "epochs").help
    assert "ppo, rllib:ppo: passes over each" in epochs.replace("rollout", "") or "ppo:" in epochs
    assert "bc, dagger: passes over the demonstrations" in epochs  # each trainer's meaning, where they differ
