import os

from hypothesis import HealthCheck, settings

# One BLAS/torch thread: with 2 threads PPO here runs up to 6x slower and jitters.
os.environ.setdefault("OMP_NUM_THREADS", "1")
try:  # torch is an optional extra
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

# Hypothesis profiles. "ci" (what `make test` and CI select): derandomized, so a clean clone
# draws the same examples every time and a pass is a pass. "fuzz" (`make test-fuzz`): a longer
# randomized search, new examples on every run, for finding what the fixed examples miss.
# "dev" (plain pytest outside CI): randomized, as many examples as "ci".
settings.register_profile("ci", max_examples=120, derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", max_examples=120, deadline=None, print_blob=True)
settings.register_profile("fuzz", max_examples=3_000, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))
