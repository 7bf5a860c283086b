"""Write the documentation's generated pages (``make docs`` runs this before Sphinx):
``docs/tasks/*.md``, one per task id of the registry, and ``docs/envs.md`` from the env
classes' docstrings, the way Gymnasium and PettingZoo generate their env pages.

    python docs/_scripts/gen_pages.py

Everything on a task page is read from its ``TaskSpec``, its preset and the spaces an env of the
task declares, so a registered task has its page with no other edit.
"""

from __future__ import annotations

import inspect
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import tdoa_env  # noqa: E402
from tdoa_env import (  # noqa: E402
    ScenarioDistribution,
    TdoaMultiEmitterEnv,
    TdoaMultiEmitterParallelEnv,
    TdoaSwarmEnv,
    TdoaSwarmParallelEnv,
    TdoaSwarmVectorEnv,
)
from tdoa_env.envs.interface import OBSERVATION_SPECS  # noqa: E402

DOCS = ROOT / "docs"
ROLE = re.compile(r":(?:func|class|data|meth|attr|mod):`~?([^`]+)`")


def markdown_docstring(obj: object) -> str:
    """A class docstring as Markdown: Sphinx roles become code spans (the tables are Markdown)."""
    text = inspect.cleandoc(obj.__doc__ or "")
    return ROLE.sub(lambda m: f"`{m.group(1).split('.')[-1]}`", text)


def _space(space: object) -> str:
    shape = getattr(space, "shape", None)
    return f"`Box({space.low.min():g}, {space.high.max():g}, {tuple(shape)}, {space.dtype})`"  # type: ignore[attr-defined]


def task_page(spec: tdoa_env.TaskSpec) -> str:
    cfg = spec.scenario.space_config
    several = cfg.n_emitters > 1
    env = (TdoaMultiEmitterEnv if several else TdoaSwarmEnv)(**spec.env_kwargs())
    par = (TdoaMultiEmitterParallelEnv if several else TdoaSwarmParallelEnv)(**spec.env_kwargs(per_agent=True))
    obs = OBSERVATION_SPECS[spec.observation]
    others = [s for s in tdoa_env.TASKS.values() if s.name == spec.name and s.version != spec.version]
    reward = ("the accuracy term `-log10(GDOP / sigma_eff)` alone; the constraints are costs in `info[\"cost\"]`"
              if spec.reward == "accuracy" else "the accuracy term minus the step's cost (the penalised reward)")
    if several:
        reward = (f"the team accuracy term (the {cfg.team_objective} over the {cfg.n_emitters} emitters of "
                  "`-log10(GDOP_e / sigma_eff)`) alone; the constraints are costs in `info[\"cost\"]`")
    rows = [
        ("Id", f"`{spec.id}`"),
        ("Short name", f"`{spec.name}` " + ("(several emitters: not in the one-emitter benchmark)" if several else
                                            "(the benchmark's `--variants`)")),
        ("Preset", f"`{spec.preset}` ({cfg.n_uavs} UAVs, sets of {cfg.n_select}, {cfg.n_steps} steps of {cfg.dt:g} s)"
         + (f"; a scenario distribution, each episode's drawn from its seed: "
            f"{', '.join(sorted(d.name for d in spec.scenario.draws))} (docs/scenarios.md)"
            if isinstance(spec.scenario, ScenarioDistribution) else "")),
        ("Observation", f"`{spec.observation}`: {obs.summary}"),
        ("Observation space (central)", _space(env.observation_space)),
        ("Action space (central)", _space(env.action_space)),
        ("Agents (PettingZoo)", f"{len(par.possible_agents)}: `uav_0` ... `uav_{len(par.possible_agents) - 1}`"),
        ("Agent observation / action",
         f"{_space(par.observation_space('uav_0'))} / {_space(par.action_space('uav_0'))}"),
        ("Selection", f"`{spec.selection}`" + (f": each step's sets for {cfg.channel}-channel receivers"
                                                if several else "")),
        ("Reward", reward),
        ("Cost budget", f"{spec.cost_budget:g} per episode (the benchmark's feasibility)"),
        ("PettingZoo name", f"`{spec.pettingzoo_name}`"),
        ("Env arguments", f"`{spec.env_kwargs()}`" if spec.env_kwargs() else "the defaults"),
    ]
    if several:
        motions = ", ".join(c.emitter_motion for c in cfg.emitter_configs)
        rows[3:3] = [("Emitters", f"{cfg.n_emitters} ({motions}); [several emitters](../emitters.md)"),
                     ("Channel", f"`{cfg.channel}`"),
                     ("Env classes", "`TdoaMultiEmitterEnv`, `TdoaMultiEmitterParallelEnv`")]
    table = "| | |\n|---|---|\n" + "".join(f"| {k} | {v} |\n" for k, v in rows)
    history = "".join(f"- `{s.id}`: reward {s.reward}, flat action {s.flat_action}\n"
                      for s in sorted(others + [spec], key=lambda s: s.version))
    summary = spec.summary[:1].upper() + spec.summary[1:]
    return (f"# {spec.id}\n\n{summary}.\n\n{table}\n"
            f"```python\nimport gymnasium as gym, pettingzoo, tdoa_env\n\nenv = gym.make(\"{spec.id}\")\n"
            f"par = pettingzoo.make(\"parallel\", \"{spec.id}\")\n```\n\n"
            f"## Version history\n\n{history}\nAny change to what an id's task is bumps its version "
            "(CHANGELOG.md); the old id keeps its behaviour.\n")


def main() -> int:
    out = DOCS / "tasks"
    out.mkdir(exist_ok=True)
    for old in out.glob("*.md"):
        old.unlink()
    names = []
    for spec in sorted(tdoa_env.TASKS.values(), key=lambda s: (-s.version, s.name)):
        name = f"{spec.name}-v{spec.version}"
        (out / f"{name}.md").write_text(task_page(spec))
        names.append(name)
    index = ("# Tasks\n\nOne page per registered id, generated from the task registry (`tdoa_env.TASKS`) and "
             "the spaces its envs declare.\n\n```{toctree}\n:maxdepth: 1\n\n" + "\n".join(names) + "\n```\n")
    (out / "index.md").write_text(index)
    envs = "# The environments\n\nGenerated from the env classes' docstrings.\n\n"
    for cls in (TdoaSwarmEnv, TdoaSwarmVectorEnv, TdoaSwarmParallelEnv, TdoaMultiEmitterEnv,
                TdoaMultiEmitterParallelEnv):
        envs += f"## `{cls.__name__}`\n\n{markdown_docstring(cls)}\n\n"
    (DOCS / "envs.md").write_text(envs)
    print(f"wrote {len(names)} task pages and envs.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
