"""Tries an install line of the README in the venv that runs it (``make test-install``).

    python tests/install_check.py core    # after pip install -e .
    python tests/install_check.py plots   # then pip install -e '.[plots]'
    python tests/install_check.py rl      # then pip install torch==2.13.0 && pip install -e '.[rl]'
    python tests/install_check.py bench   # then pip install -e '.[bench]'

Each check prints a line; the last line counts them ("N passed, M failed"); exit 1 on a failure.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SNIPPET = re.compile(r"```python\n(.*?)```\n\nprints\n\n```\n(.*?)```", re.S)  # as tests/test_docs.py
BIN = Path(sys.executable).parent


def _cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "tdoa-swarm"), *argv], cwd=cwd, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))


def core() -> list:
    def nothing_heavy():
        present = [m for m in ("torch", "stable_baselines3", "matplotlib", "ray") if importlib.util.find_spec(m)]
        assert not present, f"the core install brought {present}"

    def readme_snippets():
        snippets = SNIPPET.findall((ROOT / "README.md").read_text())
        ran = 0
        with tempfile.TemporaryDirectory() as tmp:
            for code, expected in snippets:
                if "record_episode_gif" in code:  # a GIF needs the plots extra
                    continue
                done = subprocess.run([sys.executable, "-c", code], cwd=tmp, capture_output=True, text=True,
                                      timeout=600, env=dict(os.environ, OMP_NUM_THREADS="1"))
                assert done.returncode == 0, done.stderr[-2000:]
                assert done.stdout == expected, (done.stdout, expected)
                ran += 1
        assert ran >= 3, ran

    def compare_without_plots():
        with tempfile.TemporaryDirectory() as tmp:
            done = _cli("compare", "--methods", "greedy-gradient", "--runs", "1", "--workers", "1", "--quiet",
                        "--scenario", str(_small(tmp)), "--out", "out", cwd=Path(tmp))
            assert done.returncode == 0, done.stderr[-2000:]
            assert sorted(p.name for p in (Path(tmp) / "out").iterdir()) == ["results.csv", "results.json",
                                                                             "results.md"]
            notice = [ln for ln in done.stderr.splitlines() if "plots skipped" in ln]
            assert len(notice) == 1 and "tdoa-swarm[plots]" in notice[0], done.stderr

    def train_names_the_extra():
        with tempfile.TemporaryDirectory() as tmp:
            done = _cli("train", "--timesteps", "10", cwd=Path(tmp))
            assert done.returncode == 2 and "needs the rl extra" in done.stderr, done.stderr
            assert done.stderr.count("\n") == 1, done.stderr

    def version():
        done = _cli("--version", cwd=ROOT)
        assert done.returncode == 0 and done.stdout.startswith("tdoa-swarm "), done

    return [nothing_heavy, readme_snippets, compare_without_plots, train_names_the_extra, version]


def _small(tmp: str) -> Path:
    toml = Path(tmp) / "small.toml"
    toml.write_text("n_uavs = 8\nduration = 600.0\n")
    return toml


def plots() -> list:
    def compare_writes_the_plots():
        with tempfile.TemporaryDirectory() as tmp:
            done = _cli("compare", "--methods", "greedy-gradient", "--runs", "1", "--workers", "1", "--quiet",
                        "--scenario", str(_small(tmp)), "--out", "out", cwd=Path(tmp))
            assert done.returncode == 0 and "plots skipped" not in done.stderr, done.stderr[-2000:]
            assert len(list((Path(tmp) / "out").glob("*.png"))) >= 4

    return [compare_writes_the_plots]


def rl() -> list:
    def torch_is_the_cpu_build():
        import torch

        assert torch.version.cuda is None, torch.version.cuda

    def train_and_evaluate():
        with tempfile.TemporaryDirectory() as tmp:
            done = _cli("train", "--timesteps", "200", "--n-copies", "2", "--n-steps", "50", "--batch-size", "50",
                        "--scenario", str(_small(tmp)), "--out", "runs", cwd=Path(tmp))
            assert done.returncode == 0, done.stderr[-2000:]
            model = Path(tmp) / "runs" / "ppo-central-seed0" / "model.zip"
            assert model.is_file() and (model.parent / "training_curve.png").is_file()
            done = _cli("evaluate", "--model", str(model), "--runs", "1", "--quiet", "--out", "ev", cwd=Path(tmp))
            assert done.returncode == 0, done.stderr[-2000:]

    return [torch_is_the_cpu_build, train_and_evaluate]


def bench() -> list:
    def packages():
        for m in ("mpe2", "vmas", "pyswarms", "opfunu", "scipy"):
            assert importlib.util.find_spec(m), f"{m} missing"

    def a_benchmark_runs():
        done = subprocess.run([sys.executable, "benchmarks/bench_env.py", "--seconds", "0.2", "--num-envs", "4"],
                              cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]

    return [packages, a_benchmark_runs]


def main() -> int:
    kind = sys.argv[1] if len(sys.argv) > 1 else ""
    checks = {"core": core, "plots": plots, "rl": rl, "bench": bench}.get(kind)
    if checks is None:
        print("usage: install_check.py core|plots|rl|bench", file=sys.stderr)
        return 2
    passed = failed = 0
    for check in checks():
        try:
            check()
        except Exception:  # noqa: BLE001 - every failure is reported, then counted
            failed += 1
            print(f"FAILED {kind}: {check.__name__}\n{traceback.format_exc()}")
        else:
            passed += 1
            print(f"ok {kind}: {check.__name__}")
    print(f"install check ({kind}): {passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
