import os

# One BLAS/torch thread: with 2 threads PPO here runs up to 6x slower and jitters.
os.environ.setdefault("OMP_NUM_THREADS", "1")
try:  # torch is an optional extra
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass
