"""How often the robust fix finds one NLOS receiver among six (docs/errors.md).

200 random scenes: six receivers over 10 x 10 km at 1-3 km altitude, the emitter on the ground up
to 15 km outside them, 10 m of timing noise, one receiver (any, the reference included) late by
2 km. Prints the fraction of scenes where the biased receiver is found, the fraction of robust
fixes within 3 sigma of the five clean receivers' CRLB, and of ordinary fixes beyond it.

    python benchmarks/probe_nlos.py
"""

import numpy as np

from tdoa_env import crlb, locate, locate_robust


def _sigmas(e: np.ndarray, p: np.ndarray) -> float:
    """The Mahalanobis distance of error e under covariance p."""
    return float(np.sqrt(e @ np.linalg.solve(p, e)))


def main() -> None:
    rng = np.random.default_rng(1)
    found = robust_in = plain_out = 0
    scenes, sigma = 200, 10.0
    for _ in range(scenes):
        s = np.column_stack([rng.uniform(-5e3, 5e3, (6, 2)), rng.uniform(1e3, 3e3, 6)])
        x = np.append(rng.uniform(-15e3, 15e3, 2), 0.0)
        r = np.linalg.norm(x - s, axis=-1) + sigma * rng.standard_normal(6)
        j = rng.integers(0, 6)
        r[j] += 2000.0
        dr, sig = r[0] - r[1:], np.full(6, sigma)
        p = crlb(np.delete(s, j, axis=0), x, sigma)
        fix, inliers = locate_robust(s, dr, sigma=sig)
        plain = locate(s, dr, sigma=sig)

        found += not inliers[j]
        robust_in += _sigmas(fix - x, p) <= 3.0
        plain_out += _sigmas(plain - x, p) > 3.0
    print(f"biased receiver found: {found / scenes:.1%}; robust fix within 3 sigma: {robust_in / scenes:.1%}; "
          f"ordinary fix beyond 3 sigma: {plain_out / scenes:.1%}")


if __name__ == "__main__":
    main()
