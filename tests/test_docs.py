"""The newcomer docs do what they say: every README snippet that shows its output prints exactly
that, docs/scenarios.md lists every field with the code's default, the example scenarios load
and fly, and the tutorial runs (its quick form)."""

import os
import re
import subprocess
import sys
import tomllib
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TrackerConfig

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
GUIDE = (ROOT / "docs" / "guide.md").read_text()
SNIPPET = re.compile(r"```python\n(.*?)```\n\nprints\n\n```\n(.*?)```", re.S)
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
SNIPPETS = [(page.relative_to(ROOT).as_posix(), code, out) for page in PAGES
            for code, out in SNIPPET.findall(page.read_text())]
"""Every snippet that shows its output, in the README and the docs pages: (page, code, output)."""


def _run(code: str, cwd: Path, timeout: int = 300) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_the_readme_is_short_and_has_three_snippets_with_their_output():
    assert len(SNIPPET.findall(README)) == 3 and len(README.splitlines()) <= 250
    assert len(SNIPPETS) >= 5  # the guide's too


# a snippet that renders a whole episode's GIF (~40 s) runs in the slow suite; every other one here
@pytest.mark.parametrize("page, code, expected", [
    pytest.param(page, code, out, marks=pytest.mark.slow) if "record_episode_gif" in code else (page, code, out)
    for page, code, out in SNIPPETS], ids=[f"{page}-{i}" for i, (page, _, _) in enumerate(SNIPPETS)])
def test_every_snippet_prints_what_its_page_says(page, code, expected, tmp_path):
    assert _run(code, tmp_path) == expected


def _documented(table_text: str) -> dict[str, str]:
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| `(\w+)` \| `(.*?)` \|", table_text, re.M)}


def test_docs_scenarios_lists_every_field_with_its_default():
    doc = (ROOT / "docs" / "scenarios.md").read_text()
    main_part, tracker_part = doc.split("### Tracker")
    written = (ROOT / "examples" / "scenarios" / "paper-explicit.toml").read_text()
    top, tracker = written.split("[tracker]")
    defaults = dict(re.findall(r"^(\w+) = (.*)$", top, re.M))
    tracker_defaults = dict(re.findall(r"^(\w+) = (.*)$", tracker, re.M))
    assert set(defaults) == {f.name for f in fields(ScenarioConfig)} - {"tracker"}
    assert set(tracker_defaults) == {f.name for f in fields(TrackerConfig)}
    assert _documented(main_part) == defaults
    assert _documented(tracker_part.split("## Ranges")[0]) == tracker_defaults


def test_paper_explicit_is_the_paper_scenario_as_to_toml_writes_it(tmp_path):
    ScenarioConfig().to_toml(tmp_path / "paper.toml")
    body = [ln for ln in (ROOT / "examples" / "scenarios" / "paper-explicit.toml").read_text().splitlines()
            if not ln.startswith("#")]
    want = [ln for ln in (tmp_path / "paper.toml").read_text().splitlines() if not ln.startswith("#")]
    assert body == want
    assert ScenarioConfig.from_spec(str(ROOT / "examples" / "scenarios" / "paper-explicit.toml")) == ScenarioConfig()


@pytest.mark.parametrize("path", sorted((ROOT / "examples" / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_every_example_scenario_loads_and_flies(path):
    with open(path, "rb") as fh:
        assert tomllib.load(fh)  # plain TOML
    env = TdoaSwarmEnv(str(path))
    env.reset(seed=0)
    for _ in range(3):
        obs, reward, *_ = env.step(np.zeros(env.action_space.shape))
        assert np.isfinite(obs).all() and np.isfinite(reward)
    assert path.name in (ROOT / "docs" / "scenarios.md").read_text() and path.name in GUIDE


def test_record_episode_gif_flies_a_harness_policy_and_writes_atomically(tmp_path):
    import tdoa_env
    from baselines.harness import make_policy

    env = TdoaSwarmEnv(ScenarioConfig(duration=240.0), render_mode="rgb_array")
    target = tmp_path / "ep.gif"
    target.write_bytes(b"old")
    path = tdoa_env.record_episode_gif(env, make_policy("greedy-gradient"), target, seed=3)
    from PIL import Image

    with Image.open(path) as im:
        assert im.n_frames == 5 and im.size == (800, 360)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.gif"]  # no temporary left behind
    with pytest.raises(ValueError, match="policy"):
        tdoa_env.record_episode_gif(env, object(), tmp_path / "x.gif", seed=3)
    with pytest.raises(ValueError, match="rgb_array"):
        tdoa_env.record_episode_gif(TdoaSwarmEnv(), make_policy("random"), tmp_path / "y.gif")
    for fps in (0, 0.001, 5000, True, float("nan")):
        with pytest.raises(ValueError, match="fps"):
            tdoa_env.envs.save_gif([np.zeros((2, 2, 3), np.uint8)], tmp_path / "z.gif", fps=fps)
    with pytest.raises(ValueError, match="max_steps"):
        tdoa_env.record_episode_gif(env, make_policy("random"), tmp_path / "w.gif", max_steps=True)
    # a policy that chooses its set otherwise than the env is refused, not drawn as another method
    for name in ("fixed", "screening"):
        with pytest.raises(ValueError, match="selection"):
            tdoa_env.record_episode_gif(env, make_policy(name), tmp_path / "v.gif", seed=3)
    fixed_env = TdoaSwarmEnv(ScenarioConfig(duration=240.0), selection="fixed", render_mode="rgb_array")
    assert tdoa_env.record_episode_gif(fixed_env, make_policy("fixed"), tmp_path / "u.gif", seed=3).is_file()


@pytest.mark.slow  # ~45 s; its steps (train, evaluate, GIF) are each tested in the default suite
def test_the_tutorial_runs_and_a_rerun_reuses_its_model(tmp_path):
    pytest.importorskip("stable_baselines3")
    cmd = [sys.executable, str(ROOT / "examples" / "tutorial.py"), "--quick", "--out", str(tmp_path / "t")]
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "1. training dagger-substitute-parallel-relative-seed0" in first.stdout
    assert re.search(r"dagger \(ours\)\s+return\s+-?\d+\.\d\s+mean fix error\s+\d+\.\d{3} km", first.stdout)
    assert (tmp_path / "t" / "episode.gif").stat().st_size > 10_000
    model = tmp_path / "t" / "runs-quick" / "dagger-substitute-parallel-relative-seed0" / "model.zip"
    before = model.stat().st_mtime_ns
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert again.returncode == 0 and "1. reusing" in again.stdout and model.stat().st_mtime_ns == before
    # a run killed before its model was written is trained again, not a traceback
    model.unlink()
    third = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert third.returncode == 0 and "1. training" in third.stdout and model.is_file(), third.stderr[-2000:]


def test_record_episode_gif_checks_its_arguments_before_flying(tmp_path):
    import tdoa_env

    env = TdoaSwarmEnv(ScenarioConfig(duration=240.0), render_mode="rgb_array")
    flown = []

    def policy(obs, info):
        flown.append(1)
        return np.zeros((20, 3))

    with pytest.raises(ValueError, match="fps"):
        tdoa_env.record_episode_gif(env, policy, tmp_path / "a.gif", seed=0, fps=0)
    with pytest.raises(ValueError, match=r"folder .*nope.* does not exist"):
        tdoa_env.record_episode_gif(env, policy, tmp_path / "nope" / "dir" / "g.gif", seed=0)
    with pytest.raises(ValueError, match="is a directory"):
        tdoa_env.record_episode_gif(env, policy, tmp_path, seed=0)
    assert not flown and env.render_mode == "rgb_array"
    # numpy's numbers are numbers
    path = tdoa_env.record_episode_gif(env, policy, tmp_path / "b.gif", seed=0, max_steps=1, fps=np.int64(4))
    assert path.is_file() and len(flown) == 1
    with pytest.raises(ValueError, match="folder"):
        tdoa_env.envs.save_gif([np.zeros((2, 2, 3), np.uint8)], tmp_path / "nope" / "z.gif", fps=np.float32(2))


def test_the_readme_task_table_lists_every_built_in_v1_id_and_links_pages_that_exist():
    from tdoa_env.tasks import task_ids

    for env_id in task_ids(1):
        assert f"`{env_id}`" in README, env_id
    for link in re.findall(r"\]\(([^)#]+)\)", README + GUIDE):
        target = (ROOT / link) if not link.startswith("http") else None
        assert target is None or target.exists() or (ROOT / "docs" / link).exists(), link
