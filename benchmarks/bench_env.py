"""Environment throughput beside its peers, measured in one process on this machine.

Run: ``python benchmarks/bench_env.py`` (``make bench``; the peers come with the ``bench``
extra); ``--single [--scenario S]`` one env only, ``--vector S`` the vector env only, on
preset S. Prints, per env step and per agent step (an env step of M agents is M agent steps):

- one ``TdoaSwarmEnv`` (M = 20, selection ``"best"``), with the numpy step and with
  ``compiled=True`` (the compiled step and features);
- one PettingZoo ``TdoaSwarmParallelEnv`` on the relative observation, numpy and compiled;
- the native ``TdoaSwarmVectorEnv`` at N = 1, 64, 256 and 1024 (``--num-envs``), each step,
  and Gymnasium's ``SyncVectorEnv`` of 64 single envs beside it; at N >= 64 also the compiled
  step on 2 threads (``threads=2``: both of this machine's cores, every other row one);
- MPE2's ``simple_spread`` parallel env, whichever version the installed MPE2 ships (named in
  the output), with its default 3 agents and with 20 (the swarm's count);
- VMAS on CPU (``navigation``, 20 agents, torch on 1 thread), batched at the same N;

and the ratios: the single env against MPE2, the vector env against VMAS at each N. Actions are
uniform random, drawn before timing. A peer that is not installed is named, never skipped
silently.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import pkgutil
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import rate  # noqa: E402

import tdoa_env  # noqa: E402

AGENTS = 20  # the paper swarm's UAVs


def has_compiled() -> bool:
    """Whether this tdoa_env has the compiled step (the envs' ``compiled`` argument): an older
    commit, measured through ``compare_commits.sh``, has not."""
    return "compiled" in inspect.signature(tdoa_env.TdoaSwarmEnv.__init__).parameters


def has_threads() -> bool:
    """Whether this tdoa_env's vector env steps parts of its batch in threads (``threads``)."""
    return "threads" in inspect.signature(tdoa_env.TdoaSwarmVectorEnv.__init__).parameters


def compiled_kw(compiled: bool) -> dict[str, Any]:
    return {"compiled": True} if compiled and has_compiled() else {}


def single_env_rate(seconds: float, compiled: bool = False, scenario: str | None = None) -> float:
    """steps/s of one env: the paper's v0 id, or ``TdoaSwarmEnv`` on the preset ``scenario``."""
    env = (gym.make(tdoa_env.ENV_ID, **compiled_kw(compiled)) if scenario is None else
           tdoa_env.TdoaSwarmEnv(tdoa_env.ScenarioConfig.from_spec(scenario), **compiled_kw(compiled)))
    acts = np.random.default_rng(0).uniform(-1, 1, (256,) + env.action_space.shape).astype(np.float32)
    env.reset(seed=0)
    state = {"k": 0}

    def run() -> int:
        for _ in range(50):
            _, _, term, trunc, _ = env.step(acts[state["k"] % 256])
            state["k"] += 1
            if term or trunc:
                env.reset()
        return 50

    return rate(run, seconds)


def parallel_env_rate(seconds: float, compiled: bool = False, observation: str = "relative") -> float:
    """steps/s of one PettingZoo ``TdoaSwarmParallelEnv`` (the paper scenario, dicts of M agents
    in and out, as MPE2's parallel env), on the size-agnostic ``observation`` the learned
    policies read."""
    env = tdoa_env.TdoaSwarmParallelEnv(tdoa_env.ScenarioConfig(), observation=observation, **compiled_kw(compiled))
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.possible_agents} for _ in range(16)]
    return pettingzoo_rate(env, lambda k: acts[k % 16], seconds)


def pettingzoo_rate(env: Any, actions: Any, seconds: float) -> float:
    """steps/s of a PettingZoo parallel env stepped with ``actions(k)`` (the k-th step's dict),
    reset whenever its agents are done: the one loop of every PettingZoo row."""
    env.reset(seed=0)
    state = {"k": 0}

    def run() -> int:
        for _ in range(50):
            if not env.agents:
                env.reset()
            env.step(actions(state["k"]))
            state["k"] += 1
        return 50

    return rate(run, seconds)


def batched_rate(step: Any, acts: list[Any], n: int, seconds: float) -> float:
    """env-steps/s of ``step(action)`` over N envs at once, cycling through the drawn ``acts``
    (at least 64 env steps a call, so that N = 1 is not timer-bound)."""
    state = {"k": 0}
    reps = max(1, 64 // n)

    def run() -> int:
        for _ in range(reps):
            step(acts[state["k"] % len(acts)])
            state["k"] += 1
        return reps * n

    return rate(run, seconds)


def vector_rate(vec: gym.vector.VectorEnv, seconds: float) -> float:
    """env-steps/s (N per batched step)."""
    acts = np.random.default_rng(0).uniform(-1, 1, (16,) + vec.action_space.shape).astype(np.float32)
    vec.reset(seed=0)
    return batched_rate(vec.step, list(acts), vec.num_envs, seconds)


def mpe_module() -> Any | None:
    """The newest ``simple_spread_vN`` the installed MPE2 ships, or None without MPE2."""
    try:
        import mpe2
    except ImportError:
        return None
    names = sorted((m.name for m in pkgutil.iter_modules(mpe2.__path__) if m.name.startswith("simple_spread_v")),
                   key=lambda s: int(s.rsplit("v", 1)[1]))
    return importlib.import_module(f"mpe2.{names[-1]}") if names else None


def mpe_rate(module: Any, n_agents: int, seconds: float) -> float:
    env = module.parallel_env(N=n_agents, max_cycles=25)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    space = env.action_space(env.possible_agents[0])
    acts = rng.integers(0, space.n, (256, n_agents)) if hasattr(space, "n") else None

    def actions(k: int) -> dict[str, Any]:  # built at each step, as the MPE2 rows always were
        row = acts[k % 256] if acts is not None else None
        return {a: (row[i] if row is not None else env.action_space(a).sample()) for i, a in enumerate(env.agents)}

    return pettingzoo_rate(env, actions, seconds)


def vmas_rate(n_envs: int, seconds: float) -> float | None:
    """env-steps/s of VMAS ``navigation`` (AGENTS agents, CPU, 1 torch thread), or None."""
    try:
        import torch
        with warnings.catch_warnings():  # VMAS imports the retired gym, which warns at import
            warnings.simplefilter("ignore")
            import vmas
    except ImportError:
        return None
    torch.set_num_threads(1)
    env = vmas.make_env("navigation", num_envs=n_envs, device="cpu", continuous_actions=True, seed=0,
                        n_agents=AGENTS)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [[torch.rand((n_envs, env.get_agent_action_size(a)), generator=gen) * 2 - 1 for a in env.agents]
            for _ in range(4)]
    return batched_rate(env.step, acts, n_envs, seconds)


def main() -> None:
    # the paper's v0 id is measured (the same task as the earlier figures): its deprecation notice is not news
    warnings.filterwarnings("ignore", message=".*is out of date.*")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="time per measurement")
    parser.add_argument("--num-envs", default="1,64,256,1024", help="comma-separated N of the batched envs")
    parser.add_argument("--single", action="store_true",
                        help="one env only: the best of 3 measurements (to compare commits in turn)")
    parser.add_argument("--scenario", default=None,
                        help="with --single: a preset other than the paper's (a scenario not tuned on)")
    parser.add_argument("--vector", default=None, metavar="PRESET",
                        help="the native vector env only, on this preset, at each --num-envs: numpy, compiled and "
                             "compiled on 2 threads (those the tree has)")
    args = parser.parse_args()
    if args.vector is not None:
        cfg = tdoa_env.ScenarioConfig.from_spec(args.vector)
        modes = [{}] + ([compiled_kw(True)] if has_compiled() else []) + (
            [{**compiled_kw(True), "threads": 2}] if has_threads() else [])
        for n in (int(x) for x in args.num_envs.split(",")):
            for kw in modes:
                vec = tdoa_env.TdoaSwarmVectorEnv(n, cfg, **kw)
                best = max(vector_rate(vec, args.seconds) for _ in range(3))
                vec.close()
                label = ", ".join(f"{k}={v}" for k, v in kw.items()) or "numpy"
                print(f"TdoaSwarmVectorEnv, {args.vector}, N = {n}, {label}: {best:.0f} env-steps/s")
        return
    if args.single:
        where = "" if args.scenario is None else f", {args.scenario}"
        best = max(single_env_rate(args.seconds, scenario=args.scenario) for _ in range(3))
        print(f"TdoaSwarmEnv{where}: {best:.0f} steps/s")
        if has_compiled():
            best = max(single_env_rate(args.seconds, compiled=True, scenario=args.scenario) for _ in range(3))
            print(f"TdoaSwarmEnv{where}, compiled=True: {best:.0f} steps/s")
        if args.scenario is None:
            for compiled in (False, True) if has_compiled() else (False,):
                best = max(parallel_env_rate(args.seconds, compiled) for _ in range(3))
                print(f"TdoaSwarmParallelEnv, relative{', compiled=True' if compiled else ''}: {best:.0f} steps/s")
        return
    sizes = [int(x) for x in args.num_envs.split(",")]

    def line(label: str, per_env: float, agents: int, unit: str = "steps/s") -> None:
        print(f"  {label:<52} {per_env:10.0f} {unit:<14} {per_env * agents:11.0f} agent-steps/s")

    def both(measure: Any, label: str) -> tuple[float, float | None]:
        """One env's numpy and (where the tree has it) compiled steps/s, printed."""
        slow = measure(args.seconds)
        line(label, slow, AGENTS)
        if not has_compiled():
            print(f"  {label}, compiled=True: not in this tdoa_env")
            return slow, None
        quick = measure(args.seconds, compiled=True)
        line(f"{label}, compiled=True", quick, AGENTS)
        print(f"    compiled / numpy: {quick / slow:.2f}x")
        return slow, quick

    print("environment throughput beside its peers (this machine, one process)")
    one, fast = both(single_env_rate, "TdoaSwarmEnv, M = 20, selection 'best'")
    _, fast_par = both(parallel_env_rate, "TdoaSwarmParallelEnv, relative obs")
    mpe = mpe_module()
    mpe_rates: dict[int, float] = {}
    if mpe is None:
        print("  MPE2 simple_spread: not installed (pip install '.[bench]')")
    else:
        name = mpe.__name__.rsplit(".", 1)[1]
        for n_agents in (3, AGENTS):
            mpe_rates[n_agents] = mpe_rate(mpe, n_agents, args.seconds)
            line(f"MPE2 {name} parallel env, {n_agents} agents", mpe_rates[n_agents], n_agents)
        for n_agents, r in mpe_rates.items():
            for label, mine in (("TdoaSwarmEnv", one), ("TdoaSwarmEnv compiled", fast),
                                ("TdoaSwarmParallelEnv compiled", fast_par)):
                if mine is not None:
                    print(f"    {label} / MPE2 ({n_agents} agents): {mine / r:.2f}x per env step, "
                          f"{mine * AGENTS / (r * n_agents):.2f}x per agent step")

    sync = vector_rate(gym.make_vec(tdoa_env.ENV_ID, num_envs=64, vectorization_mode="sync"), args.seconds)
    line("SyncVectorEnv of 64 TdoaSwarmEnv", sync, AGENTS, "env-steps/s")
    for n in sizes:
        native = vector_rate(gym.make_vec(tdoa_env.ENV_ID, num_envs=n), args.seconds)
        line(f"TdoaSwarmVectorEnv, N = {n} (native batch)", native, AGENTS, "env-steps/s")
        if has_compiled():
            vec = gym.make_vec(tdoa_env.ENV_ID, num_envs=n, **compiled_kw(True))
            fast_vec = vector_rate(vec, args.seconds)
            line(f"TdoaSwarmVectorEnv, N = {n}, compiled=True", fast_vec, AGENTS, "env-steps/s")
            print(f"    compiled / numpy step at N = {n}: {fast_vec / native:.2f}x")
            if has_threads() and n >= 64:  # both cores: not beside a training (the other rows use one)
                vec = gym.make_vec(tdoa_env.ENV_ID, num_envs=n, **compiled_kw(True), threads=2)
                threaded = vector_rate(vec, args.seconds)
                vec.close()
                line(f"TdoaSwarmVectorEnv, N = {n}, compiled=True, 2 threads", threaded, AGENTS, "env-steps/s")
                print(f"    2 threads / 1 at N = {n}: {threaded / fast_vec:.2f}x")
        if n == 64:
            print(f"    native / sync at N = 64: {native / sync:.1f}x")
        peer = vmas_rate(n, args.seconds)
        if peer is None:
            print("  VMAS: not installed (pip install '.[bench]')")
            continue
        line(f"VMAS navigation, {AGENTS} agents, CPU, N = {n}", peer, AGENTS, "env-steps/s")
        print(f"    TdoaSwarmVectorEnv / VMAS at N = {n}: {native / peer:.2f}x (the same agent count)")


if __name__ == "__main__":
    main()
