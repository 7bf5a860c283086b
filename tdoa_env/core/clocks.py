"""Receiver clocks: offset models and the CRLB with the offsets as nuisance parameters.

A TDOA fix assumes the receivers share one clock. A receiver whose clock is off by ``delta``
seconds reports every time of arrival ``delta`` late, a range error of ``c * delta`` metres
(:data:`~tdoa_env.core.accuracy.SPEED_OF_LIGHT`). Receivers in one *group* share a clock (and
its offset); the fusion centre knows each group offset's statistics (a zero-mean Gaussian of std
``clock_std``, m), never its value. Seconds in (:class:`ClockModel`), metres inside.

The bound (:func:`clock_crlb`) is the time-of-arrival Fisher information over the emitter
position, the unknown emission time and the group offsets, their prior added, with everything
but the position eliminated by the Schur complement (Wang & Ho, IEEE TSP 61(18), 2013, for
groups of synchronised receivers with unknown offsets). Its limits, each a test:

- ``clock_std = 0`` (or one group: a common offset is absorbed by the emission time): the
  synchronised bound :func:`~tdoa_env.core.geometry.crlb`;
- every receiver its own group with std ``s``: the synchronised bound with timing std
  ``hypot(sigma_toa, s)`` (a Gaussian offset per receiver is white timing noise);
- never below the synchronised bound, growing with ``clock_std``; every receiver its own group
  with unknown offsets (``inf``) and no beacon: no fix at all (+inf).

A *beacon* at a known position, heard by the same receivers at the same time with timing std
``beacon_sigma`` (m), calibrates the offsets: its times of arrival see the same group offsets
and its own emission time. As ``beacon_sigma`` goes to 0 the bound goes to the synchronised one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import is_real, norm, real_array, std_array
from .accuracy import SPEED_OF_LIGHT
from .geometry import _as_points, _degenerate, _unit_vectors

__all__ = ["CLOCK_KINDS", "ClockModel", "clock_crlb", "clock_gdop", "draw_clock_offsets", "advance_clock",
           "offset_std", "beacon_correction"]

FloatArray = NDArray[np.float64]

MAX_RELATIVE_STD = 1e150
"""A clock std beyond this many times the least precise receiver's timing std is taken as unknown
(no prior): its precision would underflow."""
MAX_PRECISION = 1e16
"""Prior and beacon precisions are capped at this (relative to the least precise receiver's): a
clock std below 1e-8 of the timing std is known, as 0 is."""

CLOCK_KINDS = ("synchronised", "disciplined", "free-running")
"""The clock models: one shared clock; GNSS-disciplined (a fresh white offset of ``std_s`` per
fix); free-running (offset and drift as random walks between fixes, from zero at the last sync)."""


@dataclass(frozen=True)
class ClockModel:
    """A receiver clock, in seconds (SI).

    Attributes:
        kind: one of :data:`CLOCK_KINDS`.
        std_s: ``"disciplined"``: the offset's std per fix, s (e.g. 20e-9 for a GNSS-disciplined
            oscillator). ``"free-running"``: the offset's random-walk intensity, s/sqrt(s).
        drift_std_s: ``"free-running"``: the drift's random-walk intensity, (s/s)/sqrt(s).
    """

    kind: str = "synchronised"
    std_s: float = 0.0
    drift_std_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in CLOCK_KINDS:
            raise ValueError(f"kind must be one of {CLOCK_KINDS}, got {self.kind!r}")
        for name in ("std_s", "drift_std_s"):
            value = getattr(self, name)
            if not is_real(value) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.kind != "free-running" and self.drift_std_s:
            raise ValueError(f"drift_std_s is for the free-running clock, not {self.kind!r}")
        if self.kind == "synchronised" and self.std_s:
            raise ValueError("std_s is for the disciplined and free-running clocks: a synchronised clock has none")


def offset_std(model: ClockModel, t_since_sync: ArrayLike) -> FloatArray:
    """The std the fusion centre knows of a clock's offset, as range, m, shape of ``t_since_sync``
    (s since the clock was last synchronised, >= 0).

    Synchronised: 0. Disciplined: ``c * std_s`` whatever the time. Free-running (offset a random
    walk of intensity q0 plus the integral of a drift random walk of intensity q1, both zero at
    the sync): ``c * sqrt(q0^2 t + q1^2 t^3 / 3)``."""
    t = real_array("t_since_sync", t_since_sync)
    if (t < 0).any() or not np.isfinite(t).all():
        raise ValueError("t_since_sync must be finite and >= 0")
    if model.kind == "synchronised":
        return np.zeros_like(t)
    if model.kind == "disciplined":
        return np.full_like(t, SPEED_OF_LIGHT * model.std_s)
    return SPEED_OF_LIGHT * np.sqrt(model.std_s**2 * t + model.drift_std_s**2 * t**3 / 3.0)


def draw_clock_offsets(model: ClockModel, state: ArrayLike, dt: float, rng: np.random.Generator
                       ) -> tuple[FloatArray, FloatArray]:
    """One fix's clock offsets, m, and the clocks' next state.

    Args:
        model: the clocks' model (every clock of the call alike).
        state: (..., 2) each clock's (offset, drift) in (s, s/s) after the previous fix (zeros
            at a sync).
        dt: s since the previous fix (> 0).
        rng: the generator every draw comes from (synchronised clocks draw nothing).

    Returns:
        ((...) offsets as range, m; (..., 2) the new state). Disciplined clocks draw a fresh
        offset each fix (the state carries it); free-running ones integrate the drift
        (exactly: the discretised integrated random walk, whose variance is :func:`offset_std`'s).
    """
    x = real_array("state", state)
    if x.shape[-1:] != (2,) or not np.isfinite(x).all():
        raise ValueError(f"state must be finite with shape (..., 2), got {x.shape}")
    if not (is_real(dt) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    if model.kind == "synchronised":
        return np.zeros(x.shape[:-1]), np.zeros_like(x)
    return advance_clock(model, x, dt, rng.standard_normal(x.shape))


def advance_clock(model: ClockModel, state: FloatArray, tau: ArrayLike, noise: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
    """:func:`draw_clock_offsets` given its draws (validated arguments; the deterministic core
    the simulation calls with draws made beforehand).

    Args:
        model: the clocks' model. state: (..., 2) (offset s, drift s/s) after the previous fix.
        tau: s since the previous fix, scalar or (...) (>= 0; 0 with a zero state: a clock just
            synchronised, offset 0 unless disciplined).
        noise: (..., 2) standard normals (a disciplined clock uses the first).

    Returns:
        ((...) offsets as range, m; (..., 2) the new state).
    """
    if model.kind == "synchronised":
        return np.zeros(state.shape[:-1]), np.zeros_like(state)
    if model.kind == "disciplined":
        offset = model.std_s * noise[..., 0]
        return SPEED_OF_LIGHT * offset, np.stack([offset, np.zeros_like(offset)], axis=-1)
    q0, q1 = model.std_s, model.drift_std_s
    t = np.asarray(tau, dtype=np.float64)
    # the Cholesky factor [[a, 0], [b, c]] of the integrated random walk's covariance over tau,
    # [[q0^2 t + q1^2 t^3 / 3, q1^2 t^2 / 2], [q1^2 t^2 / 2, q1^2 t]], in closed form
    a = np.sqrt(q0**2 * t + q1**2 * t**3 / 3.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(a > 0, q1**2 * t**2 / 2.0 / np.where(a > 0, a, 1.0), 0.0)
    c = np.sqrt(np.maximum(q1**2 * t - b * b, 0.0))
    offset = state[..., 0] + state[..., 1] * t + a * noise[..., 0]
    drift = state[..., 1] + b * noise[..., 0] + c * noise[..., 1]
    return SPEED_OF_LIGHT * offset, np.stack([offset, drift], axis=-1)


def clock_crlb(
    sensors: ArrayLike,
    emitter: ArrayLike,
    sigma_toa: ArrayLike = 1.0,
    clock_std: ArrayLike = 0.0,
    groups: ArrayLike | None = None,
    sigma_pos: ArrayLike = 0.0,
    beacon: ArrayLike | None = None,
    beacon_sigma: ArrayLike = 1.0,
) -> FloatArray:
    """The CRLB of the emitter position with the receivers' clock offsets as nuisance parameters,
    (..., 3, 3), m^2 (see the module doc for the model and its limits).

    Args:
        sensors: (..., n, 3) receivers (n >= 4), m. emitter: (..., 3), m.
        sigma_toa: timing std as range, m: scalar or per receiver (..., n).
        clock_std: each group offset's prior std as range, m (``np.inf``: unknown, no prior; 0:
            known, a synchronised group): scalar or per group (..., G).
        groups: (n,) int group of each receiver, 0..G-1 (receivers of a group share a clock);
            None: every receiver its own clock (G = n).
        sigma_pos: receiver position std per axis, m, scalar or (..., n) (as range noise, as
            :func:`~tdoa_env.core.geometry.crlb` takes it). With a beacon whose ranges the fusion
            centre predicts from the same believed positions, a position error enters along
            ``u_emitter - u_beacon``: pass ``sigma_pos * |u_e - u_b|`` per receiver, as the
            simulation does (:func:`~tdoa_env.core.sim.sigma_pos_for`).
        beacon: (..., 3) a calibration beacon at a known position, m, heard by every receiver at
            the fix's time (None: no beacon). beacon_sigma: its timing std as range, m, scalar
            or per receiver (> 0).

    Returns:
        (..., 3, 3) m^2; +inf on the diagonal (0 off it) where the position is not identifiable
        (degenerate geometry, or offsets that no prior or beacon pins down).
    """
    s = _as_points("sensors", sensors, min_points=4)
    x = _as_points("emitter", emitter)
    n = s.shape[-2]
    g = np.arange(n) if groups is None else np.asarray(groups)
    if g.shape != (n,) or not np.issubdtype(g.dtype, np.integer) or (g < 0).any():
        raise ValueError(f"groups must be {n} ints >= 0 (one per receiver), got {groups!r}")
    n_groups = int(g.max()) + 1
    if set(g.tolist()) != set(range(n_groups)):
        raise ValueError(f"groups must number the groups 0..G-1 without gaps, got {g.tolist()}")
    var = std_array("sigma_toa", sigma_toa) ** 2 + std_array("sigma_pos", sigma_pos) ** 2
    cstd = _clock_std(clock_std)
    u, coincident = _unit_vectors(s, x)
    batch = _batch("sigma_toa and sigma_pos", var, n, u.shape[:-2])
    batch = _batch("clock_std", cstd, n_groups, batch)
    var = np.broadcast_to(var, batch + (n,))
    if (var <= 0).any():
        raise ValueError("sigma_toa**2 + sigma_pos**2 must be > 0 for every receiver")
    scale = var.max(axis=-1)  # relative units: the least precise receiver weighs 1
    w = scale[..., None] / var
    onehot = (g[:, None] == np.arange(n_groups)).astype(np.float64)  # (n, G)
    wg = w @ onehot  # (..., G): each group's summed weight, 1 / the variance of its weighted mean
    ubar = np.einsum("...n,...nk,ng->...gk", w, np.broadcast_to(u, batch + (n, 3)), onehot) / wg[..., None]
    # within a group the offset cancels: the receivers' deviations from the group's mean are
    # untouched by any clock (two-pass, as geometry.crlb centres)
    dev = u - np.einsum("ng,...gk->...nk", onehot, ubar)
    within = np.einsum("...n,...ni,...nj->...ij", w, dev, dev)
    # between groups: each group's weighted mean, its offset marginalised (the offset's prior
    # variance added to the mean's, never subtracted back out: no cancellation at any clock_std)
    rel = np.broadcast_to(cstd, batch + (n_groups,)) / np.sqrt(scale)[..., None]
    with np.errstate(divide="ignore", over="ignore", under="ignore"):
        a = np.where(rel > MAX_RELATIVE_STD, 0.0, np.minimum(1.0 / (rel * rel), MAX_PRECISION))  # prior precision
    nvar = 1.0 / wg
    if beacon is None:
        between = _centred_information(ubar, a / (a * nvar + 1.0))
    else:
        xb = _as_points("beacon", beacon)  # its place is known: its ranges are constants of the fix
        _batch("beacon", xb, 3, batch)
        sb = std_array("beacon_sigma", beacon_sigma, positive=True)
        _batch("beacon_sigma", sb, n, batch)
        with np.errstate(over="ignore", divide="ignore"):
            wb = np.minimum(scale[..., None] / np.broadcast_to(sb * sb, batch + (n,)), MAX_PRECISION)
        between = _beacon_between(ubar, nvar, 1.0 / (wb @ onehot), a)
    eff = within + between
    eff = (eff + np.swapaxes(eff, -1, -2)) / 2.0
    # degeneracy judged on the information normalised to its own size: a clock far noisier than
    # the timing leaves little information, but not none (geometry's absolute floor assumes the
    # receivers' own weights of at least 1)
    t = np.trace(eff, axis1=-2, axis2=-1) / 3.0
    unit = eff / np.where(t > 0, t, 1.0)[..., None, None]
    bad = (_degenerate(np.linalg.det(unit), np.trace(unit, axis1=-2, axis2=-1).copy()) | ~(t > 0)
           | coincident.any(axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.linalg.inv(np.where(bad[..., None, None], np.eye(3), eff)) * scale[..., None, None]
    return np.where(bad[..., None, None], np.where(np.eye(3, dtype=bool), np.inf, 0.0), p)


def _clock_std(clock_std: ArrayLike) -> FloatArray:
    """``clock_std`` as float64: real, not boolean, >= 0, +inf allowed (unknown)."""
    if isinstance(clock_std, (bool, np.bool_)) or np.asarray(clock_std).dtype.kind == "b":
        raise ValueError(f"clock_std must hold real numbers (a std in m), got a boolean {clock_std!r}")
    c = real_array("clock_std", clock_std)
    if np.isnan(c).any() or (c < 0).any():
        raise ValueError("clock_std must be >= 0 (np.inf: unknown)")
    return c


def _batch(name: str, a: FloatArray, width: int, batch: tuple[int, ...]) -> tuple[int, ...]:
    """The batch shape with a scalar or (..., width) argument ``a`` broadcast in (``ValueError``
    naming it otherwise)."""
    if a.ndim == 0:
        return batch
    if a.shape[-1] != width:
        raise ValueError(f"{name} must be a scalar or have {width} values on its last axis, got shape {a.shape}")
    try:
        return np.broadcast_shapes(batch, a.shape[:-1])
    except ValueError:
        raise ValueError(f"{name} of shape {a.shape} does not broadcast to the sets' {batch}") from None


def _beacon_between(ubar: FloatArray, nvar: FloatArray, mvar: FloatArray, a: FloatArray) -> FloatArray:
    """The between-group information with a beacon, (..., 3, 3), relative units.

    Per group g: the emitter's weighted mean minus the beacon's, q_g (its offset cancels: noise
    variance n_g + m_g), and the beacon's mean y_g (the beacon's emission time plus the offset:
    variance m_g plus the offset's prior 1 / a_g), correlated by -m_g. Their 2x2 inverse
    covariance, multiplied through by a_g, has no infinite entry: [[a m + 1, a m], [a m,
    a (n + m)]] / (a n m + n + m). The two emission times are then eliminated (the emitter's
    column absorbs a constant shift of the group means: they are centred first)."""
    den = a * nvar * mvar + nvar + mvar
    aa = (a * mvar + 1.0) / den  # q-q
    ab = a * mvar / den  # q-y
    ac = a * (nvar + mvar) / den  # y-y
    centre = np.einsum("...g,...gk->...k", aa, ubar) / aa.sum(-1)[..., None]
    d = ubar - centre[..., None, :]
    jxx = np.einsum("...g,...gi,...gj->...ij", aa, d, d)
    jxn = np.stack([np.einsum("...g,...gk->...k", aa, d), np.einsum("...g,...gk->...k", ab, d)], axis=-1)
    k = np.empty(aa.shape[:-1] + (2, 2))
    k[..., 0, 0] = aa.sum(-1)
    k[..., 0, 1] = k[..., 1, 0] = ab.sum(-1)
    k[..., 1, 1] = ac.sum(-1)
    k[..., 1, 1] = np.where(k[..., 1, 1] > 0, k[..., 1, 1], 1.0)  # no offset prior anywhere: the beacon's time is free
    return jxx - jxn @ np.linalg.solve(k, np.swapaxes(jxn, -1, -2))


def _centred_information(a: FloatArray, w: FloatArray) -> FloatArray:
    """sum_i w_i c_i c_i^T with c_i = a_i - sum_j w_j a_j / sum_j w_j: the information of rows
    ``a`` (..., n, p) with weights ``w`` (..., n) once a common unknown (an emission time) is
    eliminated."""
    total = w.sum(-1)[..., None]
    mean = np.einsum("...n,...np->...p", w, a) / np.where(total > 0, total, 1.0)
    c = a - mean[..., None, :]
    return np.einsum("...n,...ni,...nj->...ij", w, c, c)


def beacon_correction(range_differences: ArrayLike, beacon_range_differences: ArrayLike, sensors: ArrayLike,
                      beacon: ArrayLike) -> FloatArray:
    """The emitter's range differences with the clock offsets removed by a beacon's.

    The beacon at a known position is heard by the same receivers at the same time, so its
    measured range differences carry the same clock offsets; their excess over the beacon's true
    range differences is removed from the emitter's. What remains is each receiver's timing noise
    and the beacon's: independent per receiver with variance ``sigma_toa^2 + beacon_sigma^2``,
    so :func:`~tdoa_env.core.locate.locate` with ``sigma = hypot(sigma_toa, beacon_sigma)`` is the
    ML fix, and :func:`clock_crlb` with unknown offsets and the beacon bounds it.

    Args:
        range_differences: (..., n - 1) the emitter's, ``dr_i = r_0 - r_i``, m.
        beacon_range_differences: (..., n - 1) the beacon's, measured at the same fix, m.
        sensors: (..., n, 3) receivers, m. beacon: (..., 3) the beacon's known position, m.

    Returns:
        (..., n - 1) corrected range differences, m.
    """
    s = _as_points("sensors", sensors, min_points=2)
    xb = _as_points("beacon", beacon)
    dr = real_array("range_differences", range_differences)
    drb = real_array("beacon_range_differences", beacon_range_differences)
    n = s.shape[-2]
    for name, a in (("range_differences", dr), ("beacon_range_differences", drb)):
        if a.shape[-1:] != (n - 1,) or not np.isfinite(a).all():
            raise ValueError(f"{name} must be finite with shape (..., {n - 1}), got {a.shape}")
    rb = norm(xb[..., None, :] - s)
    return dr - (drb - (rb[..., :1] - rb[..., 1:]))


def clock_gdop(sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, clock_std: ArrayLike = 0.0,
               groups: ArrayLike | None = None, sigma_pos: ArrayLike = 0.0, beacon: ArrayLike | None = None,
               beacon_sigma: ArrayLike = 1.0) -> FloatArray:
    """sqrt(trace :func:`clock_crlb`), (...), m; +inf where the position is not identifiable."""
    p = clock_crlb(sensors, emitter, sigma_toa, clock_std, groups, sigma_pos, beacon, beacon_sigma)
    return np.sqrt(np.trace(p, axis1=-2, axis2=-1))
