"""Make the benchmark's fixed reference constants, ``tdoa_env/reference_scores.json``.

    python benchmarks/reference_scores.py [--tasks paper,relay] [--workers 2]

For every v1 task (or those named): the random policy's and the reference method's
(``substitute-safe``) mean returns and costs on env seeds 10000-10049, and the headroom (the
reference's mean GDOP over steps 2..N over the reachable lower bound's, on the first 5 of those
episodes), by :func:`baselines.scoring.compute_reference`. The file is rewritten atomically with
the named tasks replaced and the others kept. A change of code that moves these figures
re-makes them in its own commit and says so in the CHANGELOG, as the golden episodes are.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import tdoa_env
from baselines.fileio import atomic_write
from baselines.scoring import compute_reference

PATH = Path(tdoa_env.__file__).parent / "reference_scores.json"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    one_emitter = tdoa_env.tasks.task_ids(1, several=False)
    p.add_argument("--tasks", default=",".join(tdoa_env.TASKS[i].name for i in one_emitter))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--headroom-runs", type=int, default=5)
    args = p.parse_args()
    data = json.loads(PATH.read_text()) if PATH.is_file() else {}
    for name in args.tasks.split(","):
        spec = tdoa_env.task(name)
        t0 = time.perf_counter()
        data[spec.id] = compute_reference(spec.id, args.runs, 10_000, args.headroom_runs, args.workers)
        ordered = {i: data[i] for i in tdoa_env.tasks.task_ids(1, several=False) if i in data}
        atomic_write(PATH, (json.dumps(ordered, indent=1, allow_nan=False) + "\n").encode())
        d = data[spec.id]
        print(f"{name}: random {d['random']:.3f}, reference {d['reference']:.3f} (cost {d['reference_cost']:.2f}), "
              f"headroom {d['headroom']:.3f} in {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
