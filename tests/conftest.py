import functools
import os

import pytest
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


@pytest.fixture
def placeholder_figures(monkeypatch):
    """The comparison's figures drawn as one small empty figure each, under their own names and
    through the same writer (``plots.png_bytes``, which a test may break): for the tests of what
    is written where, which read no figure. Drawing the real ones costs ~1.4 s a write; the tests
    that read them (test_cli_compare_writes_every_output, test_cli_compare_into_an_existing_folder,
    the distribution's and the emitters' compare tests) draw them."""
    from matplotlib.figure import Figure

    from baselines import plots

    real = plots.figure_builders

    def placeholders(results, traj, cfg):
        return {name: functools.partial(Figure, figsize=(1, 1)) for name in real(results, traj, cfg)}

    monkeypatch.setattr(plots, "figure_builders", placeholders)
