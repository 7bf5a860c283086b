"""Reference implementations used only by the tests (straightforward, slow, obviously right)."""

import numpy as np


def rotation(q):
    """Rotation matrix from a (non-zero) quaternion."""
    q = np.asarray(q, float)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def paper_form_p(sensors, emitter, sigma_toa, sigma_pos):
    """docs/maths.md section 3, corrected eq 25-30 for 4 sensors: P = C^-1 R C^-T with C rows (c_0 - c_i)^T,
    c_i = (X - S_i)/r_i, R = diag(s_1..s_3)^2 + s_0^2 11^T, kbar_i = sigma_pos^2."""
    s = np.asarray(sensors, float)
    x = np.asarray(emitter, float)
    c = (x - s) / np.linalg.norm(x - s, axis=1)[:, None]
    cmat = c[0] - c[1:]
    st = np.broadcast_to(np.asarray(sigma_toa, float), (4,))
    var = st**2 + sigma_pos**2
    r = np.diag(var[1:]) + var[0] * np.ones((3, 3))
    ci = np.linalg.inv(cmat)
    return ci @ r @ ci.T


def fd_jacobian(f, x, h=1e-3):
    x = np.asarray(x, float)
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, -1)
