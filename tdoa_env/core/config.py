"""Scenario configuration: one frozen dataclass, SI units, the paper scenario by default.

One module though over 450 lines: most of it is the field-by-field documentation and the
validation of one dataclass, which must stay beside the fields they describe.

``ScenarioConfig()`` with no arguments is the scenario of Section V.A of the source paper
(docs/maths.md section 5). Every constant of the simulation lives here, once; derived values are
properties. Values the paper does not give are ours and are documented field by field.

All lengths are metres, times seconds, speeds m/s, angles radians.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .clocks import CLOCK_KINDS, ClockModel

if TYPE_CHECKING:
    import numpy as np
from .names import closest, unknown_name

__all__ = ["ScenarioConfig", "TrackerConfig", "ReceiverClass", "EmitterSpec", "SCENARIO_PRESETS", "EMITTER_MOTIONS",
           "LOCATORS", "CHANNEL_MODES", "TEAM_OBJECTIVES", "MAX_EMITTERS",
           "read_scenario_table", "toml_value", "DRAW_KINDS", "is_distribution_table", "shipped_scenarios"]

_KMH = 1000.0 / 3600.0

EMITTER_MOTIONS = ("waypoints", "static", "random")
"""The names ``emitter_motion`` takes: those of :data:`~tdoa_env.core.emitter.EMITTER_MODELS`
(the registry, which imports this module, checks at import that its names are these: a new
model is its function, its registry entry and its name here)."""
CHANNEL_MODES = ("single", "multi")
"""The receivers' channel modes of a scenario with several emitters (``channel``): ``"single"``,
each UAV listens to one emitter at a time (the emitters' sets are disjoint); ``"multi"``, every
UAV listens to every emitter (the sets may share UAVs)."""
TEAM_OBJECTIVES = ("mean", "worst")
"""The team accuracy over several emitters (``team_objective``): the mean over emitters of the
accuracy term (``"mean"``), or the worst emitter's (``"worst"``); docs/emitters.md."""
MAX_EMITTERS = 4
"""The most emitters a scenario holds (the first and up to 3 ``extra_emitters``)."""


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _as_float(name: str, x: Any) -> float:
    """``x`` as a float, or ``ValueError`` naming the field (non-numbers, and integers too large
    for a float: a 401-digit TOML integer)."""
    if not _is_number(x):
        raise ValueError(f"{name} must be a number, got {x!r}")
    try:
        return float(x)
    except OverflowError:
        raise ValueError(f"{name} is too large to be a float: {str(x)[:20]}... ({len(str(x))} digits)") from None


def _check_range(name: str, v: Any, lo: float, hi: float, lo_open: bool = False) -> None:
    """``ValueError`` naming the field unless ``v`` is a number in [lo, hi] ((lo, hi] with ``lo_open``)."""
    f = _as_float(name, v)
    ok = (lo < f if lo_open else lo <= f) and f <= hi
    if not ok:  # also false for NaN
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{name} must be in {interval}, got {v!r}")


# Ranges that keep the simulation's arithmetic finite (squares of lengths, products of rates and
# times, powers of range ratios all stay far from float overflow and underflow). They are wide:
# any physical scenario lies inside. Lengths in m, speeds in m/s, times in s.
MAX_LENGTH = 1e8  # 100,000 km: coordinates, ranges, radii
MAX_SPEED = 1e5  # m/s (also per-step changes of speed and climb rate)
MAX_SCENARIO_SIGMA = 1e6  # m: timing (as range) and own-position std
MIN_SIGMA_EFF = 1e-3  # m: hypot(sigma_toa, sigma_pos); below it the CRLB and the tracker underflow
MAX_EXPONENT = 4.0  # noise_range_exponent
MAX_STEPS = 1_000_000  # duration / dt
MAX_PENALTY = 1e6
MAX_UAVS = 10_000
# The exhaustive localisation-set ranking (every reset, selection "best", the planners) visits all
# C(n_uavs, n_select) sets on the fly, ~10 ns each on one core and no memory per set; beyond this
# count one ranking takes 40 s or more, so larger swarms are refused (M <= 568 for k = 4).
MAX_RANKED_SETS = 1 << 32


@dataclass(frozen=True)
class TrackerConfig:
    """Constant-velocity Kalman tracker settings.

    Attributes:
        accel_std: std of the white (piecewise-constant) acceleration of the emitter, m/s^2
            (in [0, 1e5]).
        init_speed_std: std of each velocity component at track start, m/s (in (0, 1e5]).
        gate: chi-square gate on the normalised innovation squared (3 dof); a fix above it is
            rejected as an outlier (0.999 quantile: 16.27). ``inf`` disables gating (> 0).
        max_misses: consecutive rejected fixes after which the track restarts from the fix
            (an int in [1, 1e6]).

    Out-of-range values raise ``ValueError`` naming the field.
    """

    accel_std: float = 0.02
    init_speed_std: float = 20.0
    gate: float = 16.27
    max_misses: int = 3

    def __post_init__(self) -> None:
        _check_range("tracker.accel_std", self.accel_std, 0.0, MAX_SPEED)
        _check_range("tracker.init_speed_std", self.init_speed_std, 0.0, MAX_SPEED, lo_open=True)
        # gate may be inf (no gating); NaN and values <= 0 are refused.
        _check_range("tracker.gate", self.gate, 0.0, math.inf, lo_open=True)
        if not isinstance(self.max_misses, int) or isinstance(self.max_misses, bool) or not (
                1 <= self.max_misses <= MAX_STEPS):
            raise ValueError(f"tracker.max_misses must be an int in [1, {MAX_STEPS}], got {self.max_misses!r}")


_NOISE_MODELS = ("constant", "range")
LOCATORS = ("ordinary", "robust")
"""The fusion centre's fix (``ScenarioConfig.locator``): ``"ordinary"``, :func:`~tdoa_env.core.locate.locate`
on every receiver of the set; ``"robust"``, :func:`~tdoa_env.core.nlos.locate_robust`'s consensus
over subsets of 4, which drops NLOS outliers when the set has 5 or more receivers."""
MAX_SET_SIZE = 8  # n_select_max: the robust locator's C(8, 4) = 70 candidates per fix
MAX_RECEIVER_COST = 10.0  # decades per receiver: far beyond any GDOP gain
MAX_CLOCK_STD = 1.0  # s (or s/sqrt(s), (s/s)/sqrt(s)): any physical clock lies far inside


@dataclass(frozen=True)
class ReceiverClass:
    """A class of the swarm's receivers: their timing noise and their clock (docs/errors.md).

    Attributes:
        count: UAVs in the class (an int >= 1). The classes take the swarm's UAVs in order (the
            first class UAVs 0..count-1, and so on); UAVs beyond every class are of the
            scenario's own class (``sigma_toa`` and the ``clock`` fields of the scenario).
        sigma_toa: timing std as range, m (in [0, 1e6]), at ``noise_reference_range`` with
            ``noise_model = "range"``.
        clock: one of :data:`~tdoa_env.core.clocks.CLOCK_KINDS` (``"synchronised"``).
        clock_std: ``"disciplined"``: the offset's std per fix, s; ``"free-running"``: the
            offset's random-walk intensity, s/sqrt(s) (in [0, 1]).
        clock_drift_std: ``"free-running"``: the drift's random-walk intensity, (s/s)/sqrt(s).
    """

    count: int
    sigma_toa: float
    clock: str = "synchronised"
    clock_std: float = 0.0
    clock_drift_std: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.count, int) or isinstance(self.count, bool) or not 1 <= self.count <= MAX_UAVS:
            raise ValueError(f"count must be an int in [1, {MAX_UAVS}], got {self.count!r}")
        _check_range("sigma_toa", self.sigma_toa, 0.0, MAX_SCENARIO_SIGMA)
        _clock_model("", self.clock, self.clock_std, self.clock_drift_std)
        for name in ("sigma_toa", "clock_std", "clock_drift_std"):  # plain floats: TOML writes them
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def clock_model(self) -> ClockModel:
        return ClockModel(self.clock, float(self.clock_std), float(self.clock_drift_std))


def _clock_model(prefix: str, kind: Any, std: Any, drift: Any) -> ClockModel:
    """The clock of fields ``clock``, ``clock_std``, ``clock_drift_std`` (``ValueError`` naming
    the field, with ``prefix``)."""
    if kind not in CLOCK_KINDS:
        raise ValueError(f"{prefix}clock must be one of {CLOCK_KINDS}, got {kind!r}")
    _check_range(f"{prefix}clock_std", std, 0.0, MAX_CLOCK_STD)
    _check_range(f"{prefix}clock_drift_std", drift, 0.0, MAX_CLOCK_STD)
    if kind == "synchronised" and std:
        raise ValueError(f"{prefix}clock_std is for the disciplined and free-running clocks: a synchronised clock "
                         "has none")
    if kind != "free-running" and drift:
        raise ValueError(f"{prefix}clock_drift_std is for the free-running clock, not {kind!r}")
    return ClockModel(kind, float(std), float(drift))


@dataclass(frozen=True)
class EmitterSpec:
    """One emitter beyond a scenario's first (``ScenarioConfig.extra_emitters``): its motion, as
    the ``emitter_*`` fields give the first's (same meanings, units and ranges).

    Attributes:
        waypoints: polyline of (x, y, z) points, m (at least one; every model starts at the first).
        speed: m/s (50 km/h). motion: a name of :data:`EMITTER_MOTIONS` ("waypoints").
        turn_std: heading random-walk std per step for "random", rad (0.2).
    """

    waypoints: tuple[tuple[float, float, float], ...]
    speed: float = 50.0 * _KMH
    motion: str = "waypoints"
    turn_std: float = 0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", ScenarioConfig._points("waypoints", self.waypoints, 3))
        object.__setattr__(self, "speed", _as_float("speed", self.speed))
        object.__setattr__(self, "turn_std", _as_float("turn_std", self.turn_std))
        if not isinstance(self.motion, str):
            raise ValueError(f"motion must be a string, got {self.motion!r}")

    def fields(self) -> dict[str, Any]:
        """The ``ScenarioConfig`` fields of this emitter as the first one."""
        return {"emitter_waypoints": self.waypoints, "emitter_speed": self.speed, "emitter_motion": self.motion,
                "emitter_turn_std": self.turn_std}


@dataclass(frozen=True)
class ScenarioConfig:
    """A TDOA swarm localisation scenario. The no-argument form is the paper scenario.

    Swarm and mission (paper Section V.A unless marked *ours*):
        n_uavs: M, UAVs in the swarm (20).
        n_select: UAVs in the localisation set (4; >= 4, the first is the TDOA reference).
        start_area: (x_min, x_max, y_min, y_max) of the uniform start positions, m
            ((0, 20, 0, 100) km).
        start_altitude: start altitude of every UAV, m (5 km).
        min_start_separation: *ours*, start positions are redrawn until every pair is at least
            this far apart horizontally, m (1 km).
        dt: decision step, s (60). duration: mission length, s (6000 = 100 min).

    UAV motion (docs/maths.md section 4; only ``v_max`` is the paper's, the rest are ours):
        v_max: max horizontal speed, m/s (30 km/h). v_min: min horizontal speed, m/s (0:
            rotorcraft that may hover). dv_max: max change of horizontal speed per step, m/s (4).
        dtheta_max: max heading change per step, rad (pi/2). vz_max: max climb/descent rate,
            m/s (5). dvz_max: max change of climb rate per step, m/s (5).
        z_min, z_max: altitude limits, m (0.5 km, 10 km).

    Emitter:
        emitter_waypoints: polyline of (x, y, z) points, m ((80, 20, 0) -> (100, 100, 0) km).
        emitter_speed: speed along it, m/s (50 km/h); it stops at the last waypoint.
        emitter_motion: a name of :data:`~tdoa_env.core.emitter.EMITTER_MODELS`: "waypoints"
            (paper), "static" (stays at the first waypoint) or "random" (*ours*: constant speed
            from the first waypoint, heading a random walk).
        emitter_turn_std: heading random-walk std per step for "random", rad (0.2).

    Several emitters (*ours*, docs/emitters.md; K = 1 + len(extra_emitters), at most 4):
        extra_emitters: the emitters beyond the first (whose motion the ``emitter_*`` fields
            give), each an :class:`EmitterSpec` (none: the paper's one emitter). The emissions
            are told apart (by frequency or code): each emitter has its own set, TDOA
            measurements, fix, track and CRLB. With K > 1 the clocks must be synchronised and
            ``n_select_max`` 0.
        channel: the receivers' channel mode, one of :data:`CHANNEL_MODES` ("multi": every UAV
            hears every emitter, the sets may share UAVs; "single": one emitter at a time, the
            sets are disjoint, K n_select <= n_uavs).
        team_objective: one of :data:`TEAM_OBJECTIVES`: the team accuracy over emitters that
            the reward and the sets' allocation maximise ("mean": the mean of the emitters'
            accuracy terms; "worst": the worst emitter's).
        max_emitters: the emitter slots of the several-emitter envs' observations and infos,
            padded (0: K; else in [K, 4]), so that tasks of different K can share spaces (the
            one-emitter envs, which fly K = 1 tasks, do not read it).

    Noise (the paper states none; ours, chosen so that the best static set errs ~3.4 km):
        sigma_toa: time-of-arrival std expressed as range, m (50; c * sigma_t).
        sigma_pos: std of each UAV's own position per axis, m (10).
        noise_model: "constant" or "range": sigma_toa scales as
            (range / noise_reference_range) ** noise_range_exponent (weaker signal farther away).
        noise_reference_range: m (50 km). noise_range_exponent: (1.0). The range-dependent std
            is capped at 1e6 m (the ceiling of ``sigma_toa``).

    Estimator (*ours*; the paper's fusion centre solves in 3-D):
        altitude_constraint: the fusion centre knows the emitter is on the ground (False): it
            solves the altitude-constrained fix (the pseudo-measurement z = ground_altitude with
            std altitude_std), and every GDOP (selection, reward, infos, the planners' objective)
            is the constrained one.
        ground_altitude: the surface the emitter is on, m (0: the paper's emitter, z = 0; in
            [-1e8, 1e8]); with the constraint every emitter waypoint must lie within
            altitude_std of it. altitude_std: how well it is known, m (10; in (0, 1e6]): each
            fix's pseudo-measurement is ground_altitude plus a fresh N(0, altitude_std^2) error
            (terrain-model error), and a std below a tenth of the receivers' largest range std
            is used as that tenth (see ``geometry.MAX_ALTITUDE_INFO``).

    Swarm constraints (*ours*; reported in info and penalised, never enforced silently):
        min_separation: pairs closer than this (3-D) are a collision violation, m (200).
        comm_range: a UAV whose nearest neighbour is farther is out of communication, m (50 km).
        no_fly_zones: (x, y, radius) vertical cylinders, m (none).
        penalty_separation, penalty_comm, penalty_no_fly: reward penalty per violation (1.0).

    Screened selection (*ours*; only for the env's ``selection="screened"``, the large-swarm
    alternative to the exhaustive ``"best"``, as the paper's screening does for its planner):
        screen_pool: sets kept from each full ranking (32; an int in [1, 1e6]).
        screen_period: steps between full rankings (10; an int in [1, 1e6]); between them only
            the pool, the current set and its single-member swaps are ranked.

    Measurement errors (*ours*, docs/errors.md; every one off by default, and then the episodes
    are those of a scenario without the fields, draw for draw):
        clock: the receivers' clock, one of :data:`~tdoa_env.core.clocks.CLOCK_KINDS`
            ("synchronised": one shared clock, today's ideal). clock_std: "disciplined": the
            offset's std per fix, s (e.g. 2e-8, a GNSS-disciplined oscillator); "free-running":
            the offset's random-walk intensity, s/sqrt(s) (0). clock_drift_std: "free-running":
            the drift's random-walk intensity, (s/s)/sqrt(s) (0). Each UAV has its own clock;
            the fusion centre knows the offsets' statistics, never their values.
        sync_interval: free-running clocks are synchronised at reset and every this many seconds
            (GNSS time transfer), s (0: at reset only).
        beacon: (x, y, z) of a calibration beacon at a known position, m, or empty (none). Its
            signal, heard by the set at each fix, removes every clock offset
            (:func:`~tdoa_env.core.clocks.beacon_correction`) and adds its own timing noise.
        beacon_sigma: the beacon link's timing std as range, m (10; in (0, 1e6]).
        receivers: classes of UAVs with their own timing std and clock (:class:`ReceiverClass`;
            none: every UAV is of the scenario's class).
        nlos_probability: the probability that a link is NLOS (late by an exponential bias), in
            [0, 1] (0), before the growth at grazing angles. nlos_mean_bias: the bias's mean, m
            (500; in (0, 1e6]).
        nlos_elevation_scale: the probability grows at grazing angles of the link (the UAV seen
            from the emitter, above or below): ``p + (1 - p) exp(-|elevation| / scale)``, rad (0:
            no growth; in [0, pi/2]).
        locator: one of :data:`LOCATORS` ("ordinary").
        n_select_max: the set size chosen per step (docs/errors.md, "The set size chosen per
            step"): 0 (the default) keeps every set at ``n_select``; a value in (n_select,
            min(n_uavs, 8)] lets each step's set grow to that many receivers: the
            ``n_select`` of the selection (the core, ``selected``) and up to ``n_select_max -
            n_select`` support receivers (``support``) added where they pay
            (:func:`~tdoa_env.core.sim.augment_sets`).
        receiver_cost: the price of each receiver beyond ``n_select``, in decades of error
            (log10 m) per receiver, in [0, 10] (0): what the set-size choice weighs a support
            receiver's gain against, and what the reward subtracts for it.

    Tracker: ``tracker`` is a :class:`TrackerConfig`.

    Ranges (wide enough for any physical scenario, narrow enough that the arithmetic stays
    finite; anything outside raises ``ValueError`` naming the field): coordinates and
    ``ground_altitude`` within +-1e8 m, the UAVs' altitudes, radii, separations and ranges in
    [0, 1e8] m; speeds and per-step changes of speed and climb rate in
    (0, 1e5] m/s (``v_min`` from 0); ``dt`` in (0, 1e6] s with at most 1e6 steps;
    ``dtheta_max`` in (0, 2 pi]; ``sigma_toa`` and ``sigma_pos`` in [0, 1e6] m with
    ``sigma_eff`` >= 1e-3 m; ``noise_range_exponent`` in [0, 4]; penalties in [0, 1e6];
    ``n_uavs`` <= 10,000 with C(n_uavs, n_select) <= 2**32 sets (the exhaustive ranking at every
    reset visits them all, ~10 ns each, in no memory per set: M <= 568 for n_select = 4).
    """

    n_uavs: int = 20
    n_select: int = 4
    start_area: tuple[float, float, float, float] = (0.0, 20_000.0, 0.0, 100_000.0)
    start_altitude: float = 5_000.0
    min_start_separation: float = 1_000.0
    dt: float = 60.0
    duration: float = 6_000.0
    v_max: float = 30.0 * _KMH
    v_min: float = 0.0
    dv_max: float = 4.0
    dtheta_max: float = math.pi / 2
    vz_max: float = 5.0
    dvz_max: float = 5.0
    z_min: float = 500.0
    z_max: float = 10_000.0
    emitter_waypoints: tuple[tuple[float, float, float], ...] = (
        (80_000.0, 20_000.0, 0.0),
        (100_000.0, 100_000.0, 0.0),
    )
    emitter_speed: float = 50.0 * _KMH
    emitter_motion: str = "waypoints"
    emitter_turn_std: float = 0.2
    extra_emitters: tuple[EmitterSpec, ...] = ()
    channel: str = "multi"
    team_objective: str = "mean"
    max_emitters: int = 0
    sigma_toa: float = 50.0
    sigma_pos: float = 10.0
    noise_model: str = "constant"
    noise_reference_range: float = 50_000.0
    noise_range_exponent: float = 1.0
    min_separation: float = 200.0
    comm_range: float = 50_000.0
    no_fly_zones: tuple[tuple[float, float, float], ...] = ()
    penalty_separation: float = 1.0
    penalty_comm: float = 1.0
    penalty_no_fly: float = 1.0
    screen_pool: int = 32
    screen_period: int = 10
    altitude_constraint: bool = False
    ground_altitude: float = 0.0
    altitude_std: float = 10.0
    clock: str = "synchronised"
    clock_std: float = 0.0
    clock_drift_std: float = 0.0
    sync_interval: float = 0.0
    beacon: tuple[float, ...] = ()
    beacon_sigma: float = 10.0
    receivers: tuple[ReceiverClass, ...] = ()
    nlos_probability: float = 0.0
    nlos_mean_bias: float = 500.0
    nlos_elevation_scale: float = 0.0
    locator: str = "ordinary"
    n_select_max: int = 0
    receiver_cost: float = 0.0
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        # Normalise sequences to tuples (TOML and users give lists) so the config stays hashable.
        object.__setattr__(self, "start_area", self._tuple_of_numbers("start_area", self.start_area, 4))
        object.__setattr__(
            self, "emitter_waypoints", self._points("emitter_waypoints", self.emitter_waypoints, 3)
        )
        object.__setattr__(self, "no_fly_zones", self._points("no_fly_zones", self.no_fly_zones, 3))
        empty = isinstance(self.beacon, (tuple, list)) and len(self.beacon) == 0
        object.__setattr__(self, "beacon", () if empty else self._tuple_of_numbers("beacon", self.beacon, 3))
        object.__setattr__(self, "receivers", _receiver_classes(self.receivers))
        object.__setattr__(self, "extra_emitters", _emitter_specs(self.extra_emitters))
        if isinstance(self.tracker, dict):
            object.__setattr__(self, "tracker", _tracker_from_dict(self.tracker))
        if not isinstance(self.tracker, TrackerConfig):
            raise ValueError(f"tracker must be a TrackerConfig, got {type(self.tracker).__name__}")

        for name in ("n_uavs", "n_select", "screen_pool", "screen_period", "n_select_max", "max_emitters"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ValueError(f"{name} must be an int, got {v!r}")
        if not isinstance(self.altitude_constraint, bool):
            raise ValueError(f"altitude_constraint must be true or false, got {self.altitude_constraint!r}")
        for name in ("screen_pool", "screen_period"):
            if not 1 <= getattr(self, name) <= 1_000_000:
                raise ValueError(f"{name} must be in [1, 1000000], got {getattr(self, name)!r}")
        if self.n_select < 4:
            raise ValueError(f"n_select must be >= 4 (3-D TDOA needs 4 receivers), got {self.n_select}")
        if self.n_uavs < self.n_select:
            raise ValueError(f"n_uavs ({self.n_uavs}) must be >= n_select ({self.n_select})")

        if self.n_uavs > MAX_UAVS:
            raise ValueError(f"n_uavs must be <= {MAX_UAVS}, got {self.n_uavs}")
        n_sets = math.comb(self.n_uavs, self.n_select)
        if n_sets > MAX_RANKED_SETS:
            raise ValueError(
                f"n_uavs={self.n_uavs}, n_select={self.n_select}: the exhaustive localisation-set ranking visits all "
                f"C({self.n_uavs}, {self.n_select}) = {n_sets:,} sets at every reset, more than the "
                f"{MAX_RANKED_SETS:,} supported (40 s or more per ranking); lower n_uavs or n_select")

        floats = [f.name for f in fields(self) if f.type in ("float", float)]
        for name in floats:
            v = _as_float(name, getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {getattr(self, name)!r}")
        # Each field's range (see the class docstring): (lo, hi, lo excluded).
        ranges = {
            "start_altitude": (0.0, MAX_LENGTH, False), "min_start_separation": (0.0, MAX_LENGTH, False),
            "dt": (0.0, 1e6, True), "duration": (0.0, 1e12, True),
            "v_max": (0.0, MAX_SPEED, True), "v_min": (0.0, MAX_SPEED, False), "dv_max": (0.0, MAX_SPEED, True),
            "dtheta_max": (0.0, 2 * math.pi, True), "vz_max": (0.0, MAX_SPEED, True),
            "dvz_max": (0.0, MAX_SPEED, True), "z_min": (0.0, MAX_LENGTH, False), "z_max": (0.0, MAX_LENGTH, True),
            "emitter_speed": (0.0, MAX_SPEED, True), "emitter_turn_std": (0.0, 2 * math.pi, False),
            "sigma_toa": (0.0, MAX_SCENARIO_SIGMA, False), "sigma_pos": (0.0, MAX_SCENARIO_SIGMA, False),
            "noise_reference_range": (0.0, MAX_LENGTH, True), "noise_range_exponent": (0.0, MAX_EXPONENT, False),
            "min_separation": (0.0, MAX_LENGTH, False), "comm_range": (0.0, MAX_LENGTH, True),
            "penalty_separation": (0.0, MAX_PENALTY, False), "penalty_comm": (0.0, MAX_PENALTY, False),
            "penalty_no_fly": (0.0, MAX_PENALTY, False),
            "ground_altitude": (-MAX_LENGTH, MAX_LENGTH, False), "altitude_std": (0.0, MAX_SCENARIO_SIGMA, True),
            "clock_std": (0.0, MAX_CLOCK_STD, False), "clock_drift_std": (0.0, MAX_CLOCK_STD, False),
            "sync_interval": (0.0, 1e12, False), "beacon_sigma": (0.0, MAX_SCENARIO_SIGMA, True),
            "nlos_probability": (0.0, 1.0, False), "nlos_mean_bias": (0.0, MAX_SCENARIO_SIGMA, True),
            "nlos_elevation_scale": (0.0, math.pi / 2, False), "receiver_cost": (0.0, MAX_RECEIVER_COST, False),
        }
        assert set(ranges) == set(floats), set(floats) ^ set(ranges)
        for name, (lo, hi, lo_open) in ranges.items():
            _check_range(name, getattr(self, name), lo, hi, lo_open)
        if self.duration / self.dt > MAX_STEPS:
            raise ValueError(f"duration / dt must be <= {MAX_STEPS} steps, got {self.duration / self.dt:g}")
        for name in ("start_area",):
            for v in getattr(self, name):
                _check_range(name, v, -MAX_LENGTH, MAX_LENGTH)
        for name in ("emitter_waypoints", "no_fly_zones"):
            for i, point in enumerate(getattr(self, name)):
                for v in point:
                    _check_range(f"{name}[{i}]", v, -MAX_LENGTH, MAX_LENGTH)
        if self.v_min > self.v_max:
            raise ValueError(f"v_min ({self.v_min}) must be <= v_max ({self.v_max})")
        if self.z_min >= self.z_max:
            raise ValueError(f"z_min ({self.z_min}) must be < z_max ({self.z_max})")
        if not self.z_min <= self.start_altitude <= self.z_max:
            raise ValueError(f"start_altitude ({self.start_altitude}) must lie in [z_min, z_max]")
        if self.duration < self.dt:
            raise ValueError(f"duration ({self.duration}) must be >= dt ({self.dt})")
        x0, x1, y0, y1 = self.start_area
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"start_area must be (x_min, x_max, y_min, y_max) with min < max, got {self.start_area}")
        if len(self.emitter_waypoints) < 1:
            raise ValueError("emitter_waypoints must hold at least 1 waypoint")
        if self.emitter_motion not in EMITTER_MOTIONS:
            raise ValueError(f"emitter_motion must be one of {EMITTER_MOTIONS}, got {self.emitter_motion!r}")
        if self.noise_model not in _NOISE_MODELS:
            raise ValueError(f"noise_model must be one of {_NOISE_MODELS}, got {self.noise_model!r}")
        if self.sigma_eff < MIN_SIGMA_EFF:  # also the scale of the reward and the observations
            raise ValueError(f"sigma_toa and sigma_pos give sigma_eff = hypot(sigma_toa, sigma_pos) = "
                             f"{self.sigma_eff:g} m, below {MIN_SIGMA_EFF:g} m: the CRLB and the tracker's "
                             "covariances underflow")
        if self.altitude_constraint:
            h, sh = self.ground_altitude, self.altitude_std
            off = [i for i, w in enumerate(self.emitter_waypoints) if abs(w[2] - h) > sh]
            if off:
                z = self.emitter_waypoints[off[0]][2]
                raise ValueError(
                    f"altitude_constraint: emitter_waypoints[{off[0]}] is at z = {z:g} m, more than altitude_std "
                    f"({sh:g} m) from ground_altitude ({h:g} m): the constrained estimator is for an emitter on "
                    "that surface")
        for _zx, _zy, zr in self.no_fly_zones:
            if zr <= 0:
                raise ValueError(f"no_fly_zones radius must be > 0, got {zr}")
        self._check_errors()
        self._check_emitters()
        # The start area must hold n_uavs points at min_start_separation (loose packing bound).
        area = (x1 - x0) * (y1 - y0)
        if self.n_uavs * (self.min_start_separation ** 2) > 0.5 * area:
            raise ValueError("min_start_separation is too large for n_uavs in start_area")

    def _check_emitters(self) -> None:
        """The several-emitter fields' checks; each extra emitter's fields are checked as the
        first's (``ValueError`` naming ``extra_emitters[i].field``)."""
        if self.channel not in CHANNEL_MODES:
            raise ValueError(f"channel must be one of {CHANNEL_MODES}, got {self.channel!r}")
        if self.team_objective not in TEAM_OBJECTIVES:
            raise ValueError(f"team_objective must be one of {TEAM_OBJECTIVES}, got {self.team_objective!r}")
        k_e = self.n_emitters
        if self.max_emitters < 0:
            raise ValueError(f"max_emitters must be >= 0, got {self.max_emitters}")
        if k_e > MAX_EMITTERS:
            raise ValueError(f"extra_emitters: at most {MAX_EMITTERS - 1} (K <= {MAX_EMITTERS} emitters), "
                             f"got {len(self.extra_emitters)}")
        if self.max_emitters and not k_e <= self.max_emitters <= MAX_EMITTERS:
            raise ValueError(f"max_emitters must be 0 (K) or in [K, {MAX_EMITTERS}] = [{k_e}, {MAX_EMITTERS}], "
                             f"got {self.max_emitters}")
        if k_e == 1:
            return
        if self.channel == "single" and k_e * self.n_select > self.n_uavs:
            raise ValueError(f"channel 'single': {k_e} emitters' disjoint sets of {self.n_select} need "
                             f"{k_e * self.n_select} UAVs, n_uavs is {self.n_uavs}")
        if self.n_select_max:
            raise ValueError("n_select_max: sets that grow are for one emitter; with extra_emitters it must be 0")
        if not self.clocks_synchronised:
            raise ValueError("clock: with extra_emitters every receiver's clock must be 'synchronised' (a UAV's "
                             "clock offset is one for all the emitters it hears; not modelled)")
        for i, e in enumerate(self.extra_emitters):
            try:
                dataclasses.replace(self, extra_emitters=(), **e.fields())
            except ValueError as exc:
                msg = str(exc)
                for mine, theirs in (("emitter_waypoints", "waypoints"), ("emitter_speed", "speed"),
                                     ("emitter_motion", "motion"), ("emitter_turn_std", "turn_std")):
                    msg = msg.replace(mine, theirs)
                raise ValueError(f"extra_emitters[{i}].{msg}") from None

    def _check_errors(self) -> None:
        """The measurement-error fields' joint checks (each field's range is checked above)."""
        _clock_model("", self.clock, self.clock_std, self.clock_drift_std)
        if self.locator not in LOCATORS:
            raise ValueError(f"locator must be one of {LOCATORS}, got {self.locator!r}")
        if self.n_select_max and not self.n_select < self.n_select_max <= min(self.n_uavs, MAX_SET_SIZE):
            raise ValueError(f"n_select_max must be 0 (sets of n_select) or in (n_select, min(n_uavs, {MAX_SET_SIZE})] "
                             f"= ({self.n_select}, {min(self.n_uavs, MAX_SET_SIZE)}], got {self.n_select_max}")
        if self.receiver_cost and not self.n_select_max:
            raise ValueError("receiver_cost prices the receivers beyond n_select: it needs n_select_max > n_select "
                             f"(got receiver_cost = {self.receiver_cost:g} with n_select_max = 0)")
        counted = sum(c.count for c in self.receivers)
        if counted > self.n_uavs:
            raise ValueError(f"receivers: the classes count {counted} UAVs, more than n_uavs ({self.n_uavs})")
        if self.beacon:
            for i, (zx, zy, zr) in enumerate(self.no_fly_zones):
                if math.hypot(self.beacon[0] - zx, self.beacon[1] - zy) < zr:
                    raise ValueError(f"beacon {self.beacon} lies inside no_fly_zones[{i}]: a calibration beacon "
                                     "stands where the swarm may fly, outside every no-fly zone")
        for i, c in enumerate(self.receivers):
            if math.hypot(c.sigma_toa, self.sigma_pos) < MIN_SIGMA_EFF:
                raise ValueError(f"receivers[{i}].sigma_toa and sigma_pos give hypot = "
                                 f"{math.hypot(c.sigma_toa, self.sigma_pos):g} m, below {MIN_SIGMA_EFF:g} m: the CRLB "
                                 "and the tracker's covariances underflow")

    @functools.cached_property
    def _memo(self) -> dict[str, Any]:
        """Values derived from this config, built once per config object (:meth:`derived`)."""
        return {}

    def derived(self, key: str, build: Callable[[ScenarioConfig], Any]) -> Any:
        """``build(self)``, built on the first call for ``key`` and kept with this config object
        (configs are frozen, so it never goes stale): what the simulation derives from a config at
        every step (the compiled step's scalars and tables). ``build`` must return what every
        caller only reads (tuples; arrays nobody writes to)."""
        memo = self._memo
        if key not in memo:
            memo[key] = build(self)
        return memo[key]

    @functools.cached_property
    def uav_classes(self) -> tuple[ReceiverClass, ...]:
        """Every UAV's receiver class, (M,) in UAV order: the classes of ``receivers`` for the
        first UAVs, the scenario's own (``sigma_toa`` and clock fields) for the rest. Built once
        per config (the simulation reads it at every bound of a scenario with clocks)."""
        own = ReceiverClass(1, self.sigma_toa, self.clock, self.clock_std, self.clock_drift_std)
        out = [c for c in self.receivers for _ in range(c.count)]
        return tuple(out + [own] * (self.n_uavs - len(out)))

    @staticmethod
    def _tuple_of_numbers(name: str, value: Any, length: int) -> tuple[float, ...]:
        if not isinstance(value, (tuple, list)) or len(value) != length:
            raise ValueError(f"{name} must be a sequence of {length} numbers, got {value!r}")
        out = tuple(_as_float(name, v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise ValueError(f"{name} must hold finite numbers, got {value!r}")
        return out

    @classmethod
    def _points(cls, name: str, value: Any, length: int) -> tuple[tuple[float, ...], ...]:
        if not isinstance(value, (tuple, list)):
            raise ValueError(f"{name} must be a list of {length}-number points, got {value!r}")
        return tuple(cls._tuple_of_numbers(f"{name}[{i}]", p, length) for i, p in enumerate(value))

    # ------------------------------------------------------------------ derived values
    @property
    def n_steps(self) -> int:
        """Decision steps in a mission: floor(duration / dt) (100 for the paper)."""
        return int(math.floor(self.duration / self.dt + 1e-9))

    @property
    def sigma_altitude(self) -> float | None:
        """The estimator's altitude std, m: ``altitude_std`` with the constraint, None without."""
        return self.altitude_std if self.altitude_constraint else None

    @property
    def set_size_max(self) -> int:
        """The most receivers a step's set holds: ``n_select_max``, or ``n_select`` when 0."""
        return self.n_select_max or self.n_select

    @property
    def n_support(self) -> int:
        """E, the support slots of a step's set: ``set_size_max - n_select`` (0: fixed sets)."""
        return self.set_size_max - self.n_select

    @functools.cached_property
    def clocks_synchronised(self) -> bool:
        """Whether every UAV's clock is synchronised: the scenario's own clock where some UAV is
        of its class, and every receiver class's (without building the classes; once per config,
        as the simulation asks at every draw)."""
        own_used = sum(c.count for c in self.receivers) < self.n_uavs
        return not ((own_used and self.clock != "synchronised") or any(c.clock != "synchronised"
                                                                         for c in self.receivers))

    @property
    def n_emitters(self) -> int:
        """K, the emitters: the first (the ``emitter_*`` fields) and ``extra_emitters``."""
        return 1 + len(self.extra_emitters)

    @property
    def emitter_slots(self) -> int:
        """The envs' emitter slots: ``max_emitters``, or K when 0."""
        return self.max_emitters or self.n_emitters

    @functools.cached_property
    def emitter_configs(self) -> tuple[ScenarioConfig, ...]:
        """The K one-emitter scenarios: emitter e's is this one with e's motion as the first's
        and no extra emitters (``(self,)`` itself with K = 1). What the simulation steps for
        that emitter's rows (:mod:`~tdoa_env.core.multi`). Built once per config."""
        if self.n_emitters == 1:
            return (self,)
        base = dataclasses.replace(self, extra_emitters=(), channel="multi", team_objective="mean", max_emitters=0)
        return (base,) + tuple(dataclasses.replace(base, **e.fields()) for e in self.extra_emitters)

    @property
    def sigma_eff(self) -> float:
        """Per-receiver range std combining timing and own-position error, m."""
        return math.hypot(self.sigma_toa, self.sigma_pos)

    @property
    def start_centre(self) -> tuple[float, float]:
        x0, x1, y0, y1 = self.start_area
        return (0.5 * (x0 + x1), 0.5 * (y0 + y1))

    @property
    def length_scale(self) -> float:
        """A length for normalising observations: the start box diagonal plus the emitter's
        distance from it plus what the swarm can fly in a mission, m."""
        x0, x1, y0, y1 = self.start_area
        cx, cy = self.start_centre
        ex, ey, _ = self.emitter_waypoints[0]
        return float(math.hypot(x1 - x0, y1 - y0) + math.hypot(ex - cx, ey - cy)
                     + self.v_max * self.duration)

    # ---------------------------------------------- what a ScenarioDistribution answers too
    @property
    def space_config(self) -> ScenarioConfig:
        """The config front-ends build their spaces from: this one (a distribution's: its base
        at the largest swarm)."""
        return self

    def for_seed(self, seed: int) -> ScenarioConfig:
        """The scenario of the episode of env seed ``seed``: this one (a distribution draws)."""
        return self

    def episode_config(self, rng: np.random.Generator) -> ScenarioConfig:
        """The scenario of the episode whose generator is ``rng``: this one, no draw (a
        distribution draws from a child of ``rng``)."""
        return self

    def varies(self, name: str) -> bool:
        """Whether the field ``name`` is drawn per episode: never (a distribution's may be)."""
        if name not in self.__dataclass_fields__:
            raise ValueError(unknown_name("scenario key", name, self.__dataclass_fields__, listing=False))
        return False

    # ------------------------------------------------------------------ I/O
    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of TOML-friendly values (tuples as lists, the tracker as a table)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "tracker":
                out[f.name] = dataclasses.asdict(v)
            elif f.name in ("receivers", "extra_emitters"):
                out[f.name] = [_plain(dataclasses.asdict(c)) for c in v]
            elif isinstance(v, tuple):
                out[f.name] = [list(p) if isinstance(p, tuple) else p for p in v]
            else:
                out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenarioConfig:
        """Build from a dict; unknown keys and wrong types raise ``ValueError`` naming the key."""
        if not isinstance(data, dict):
            raise ValueError(f"scenario must be a table, got {type(data).__name__}")
        known = {f.name: f for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known:
                raise ValueError(unknown_name("scenario key", key, known, " (every key: docs/scenarios.md)",
                                              listing=False))
            if key != "tracker" and is_distribution_table(value):
                raise ValueError(f"{key} is a {next(iter(value))}: that makes a scenario distribution, not one "
                                 "scenario (tdoa_env.load_scenario_spec reads it; docs/scenarios.md)")
            typ = known[key].type
            if typ in ("int", int) and (not isinstance(value, int) or isinstance(value, bool)):
                raise ValueError(f"{key} must be an int, got {value!r}")
            if typ in ("float", float):
                value = _as_float(key, value)
            if typ in ("str", str) and not isinstance(value, str):
                raise ValueError(f"{key} must be a string, got {value!r}")
            if key == "tracker":
                value = _tracker_from_dict(value)
            kwargs[key] = value
        return cls(**kwargs)

    @classmethod
    def from_spec(cls, spec: str | Path | ScenarioConfig) -> ScenarioConfig:
        """The scenario a user names: a preset name (``"paper"``: the paper scenario, the
        default everywhere), a path to a TOML file (see :meth:`from_toml`), or a config (returned
        as is). The one parser of "paper or a file" behind every front-end and command.

        Raises ``ValueError`` for an unknown name, a missing file and any bad value."""
        if isinstance(spec, ScenarioConfig):
            return spec
        if not isinstance(spec, (str, Path)):
            raise ValueError(f"scenario must be a preset name, a TOML path or a ScenarioConfig, got {spec!r}")
        if isinstance(spec, str) and spec in SCENARIO_PRESETS:
            return SCENARIO_PRESETS[spec]()
        path = Path(spec)
        if not path.is_file():
            near = closest(str(spec), SCENARIO_PRESETS)
            hint = f"; did you mean the preset {near!r}?" if near is not None and path.suffix != ".toml" else ""
            raise ValueError(f"scenario file not found: {spec} (nor is it a preset: "
                             f"{', '.join(SCENARIO_PRESETS)}){hint}")
        return cls.from_toml(path)

    @classmethod
    def from_toml(cls, path: str | Path) -> ScenarioConfig:
        """Read a scenario from TOML: top-level keys are the field names, ``[tracker]`` a table.

        A ``[scenario]`` table holding the fields is accepted too. Raises ``ValueError`` for
        malformed TOML, unknown keys, wrong types and impossible values.
        """
        return cls.from_dict(read_scenario_table(path))

    def to_toml(self, path: str | Path) -> None:
        """Write the scenario as TOML that :meth:`from_toml` reads back to an equal config."""
        Path(path).write_text(self.to_toml_string())

    def to_toml_string(self) -> str:
        d = self.to_dict()
        tracker = d.pop("tracker")
        receivers = d.pop("receivers")
        extra = d.pop("extra_emitters")
        lines = ["# tdoa-swarm scenario (SI units: m, s, m/s, rad)"]
        lines += [f"{k} = {toml_value(v)}" for k, v in d.items()]
        if not receivers:
            lines += ["receivers = []"]
        if not extra:
            lines += ["extra_emitters = []"]
        lines += ["", "[tracker]"]
        lines += [f"{k} = {toml_value(v)}" for k, v in tracker.items()]
        for c in receivers:
            lines += ["", "[[receivers]]"] + [f"{k} = {toml_value(v)}" for k, v in c.items()]
        for c in extra:
            lines += ["", "[[extra_emitters]]"] + [f"{k} = {toml_value(v)}" for k, v in c.items()]
        return "\n".join(lines) + "\n"


DRAW_KINDS = ("range", "choice")
"""How a scenario distribution draws a field (:mod:`~tdoa_env.core.distribution`): ``range``
(uniform in ``[low, high]``; numbers only) or ``choice`` (uniform among the values given)."""


def is_distribution_table(value: Any) -> bool:
    """Whether a scenario field's TOML value is a ``{range = ...}`` or ``{choice = ...}`` table
    (a field of a scenario distribution)."""
    return isinstance(value, dict) and len(value) == 1 and next(iter(value)) in DRAW_KINDS


def read_scenario_table(path: str | Path) -> dict[str, Any]:
    """A scenario TOML file's table (its ``[scenario]`` table if that is all it holds);
    ``ValueError`` for malformed TOML or a file that is not UTF-8."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"malformed TOML in {path}: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path} is not a UTF-8 TOML file: {exc}") from exc
    if set(data) == {"scenario"} and isinstance(data["scenario"], dict):
        data = data["scenario"]
    return data


def shipped_scenarios(folder: str, parse: Callable[[dict[str, Any]], Any], prefix: str = "",
                      first: str | None = None) -> dict[str, Callable[[], Any]]:
    """``prefix + stem`` -> a loader (``parse`` of the file's table) of each TOML file in
    ``tdoa_env/scenarios/FOLDER/`` (``""``: the folder itself), sorted, ``first`` first."""
    root = resources.files("tdoa_env.scenarios")
    root = root.joinpath(folder) if folder else root
    where = f"tdoa_env/scenarios/{folder + '/' if folder else ''}"

    def loader(name: str) -> Callable[[], Any]:
        def load() -> Any:
            return parse(tomllib.loads(root.joinpath(f"{name}.toml").read_text(encoding="utf-8")))

        load.__doc__ = f"The {prefix + name!r} scenario ({where}{name}.toml)."
        return load

    names = sorted(f.name[:-5] for f in root.iterdir() if f.name.endswith(".toml"))
    return {prefix + name: loader(name) for name in sorted(names, key=lambda n: n != first)}


SCENARIO_PRESETS: dict[str, Any] = shipped_scenarios("", lambda d: ScenarioConfig.from_dict(d), first="paper")
"""Scenario names accepted wherever a scenario is named (``ScenarioConfig.from_spec``), each a
function returning the config of a TOML file shipped in ``tdoa_env/scenarios/``: ``paper`` (the
paper's scenario, every field at its default), ``paper-ground`` (the same with the
altitude-constrained estimator: the emitter known to be on flat ground, z = 0 +- 10 m),
``swarm8``, ``swarm12``, ``swarm40`` (the paper's mission flown by 8, 12, 40 UAVs, all else
the paper's), ``swarm100`` (100 UAVs from a 50 x 120 km start box), ``manoeuvring`` (the
emitter's heading a random walk), ``range-noise`` (timing noise growing with range) and
``no-fly`` (two no-fly cylinders between the swarm and the emitter), ``partial`` (the paper's
mission, the scenario of the partially observed task, its 50 km ``comm_range`` written out),
``relay`` (the paper's mission with a 20 km ``comm_range``: the set's members need relays) and
``no-fly-wall`` (a row of no-fly cylinders across the whole way from the start box to the
emitter, with gaps). The names are the files found there: a TOML file added to the folder is a
preset."""


def _tracker_from_dict(value: Any) -> TrackerConfig:
    if isinstance(value, TrackerConfig):
        return value
    if not isinstance(value, dict):
        raise ValueError(f"tracker must be a table, got {value!r}")
    known = {f.name: f for f in fields(TrackerConfig)}
    for key, v in value.items():
        if key not in known:
            raise ValueError(unknown_name("tracker key", key, known))
        if key == "max_misses" and (not isinstance(v, int) or isinstance(v, bool)):
            raise ValueError(f"tracker.max_misses must be an int, got {v!r}")
    return TrackerConfig(**{k: (_as_float(f"tracker.{k}", v) if k != "max_misses" else v) for k, v in value.items()})


def _tables(name: str, what: str, value: Any, cls: type, required: tuple[str, ...],
            build: Callable[[dict[str, Any]], Any]) -> tuple[Any, ...]:
    """A list field of dataclass tables (TOML gives a list of tables) as a tuple of ``cls``:
    instances kept, each dict checked for unknown keys and the ``required`` ones, then
    ``build(dict)``; ``ValueError`` naming ``name[i]`` and the key (``what`` names the items)."""
    if not isinstance(value, (tuple, list)):
        raise ValueError(f"{name} must be a list of {what}, got {value!r}")
    known = {f.name for f in fields(cls)}
    out = []
    for i, c in enumerate(value):
        if isinstance(c, cls):
            out.append(c)
            continue
        if not isinstance(c, dict):
            raise ValueError(f"{name}[{i}] must be a table, got {c!r}")
        for key in c:
            if key not in known:
                raise ValueError(unknown_name(f"{name}[{i}] key", key, sorted(known)))
        if any(r not in c for r in required):
            raise ValueError(f"{name}[{i}] must give {' and '.join(required)}")
        try:
            out.append(build(c))
        except ValueError as exc:
            raise ValueError(f"{name}[{i}].{exc}") from None
    return tuple(out)


def _receiver_classes(value: Any) -> tuple[ReceiverClass, ...]:
    """``receivers`` as a tuple of :class:`ReceiverClass` (:func:`_tables`)."""
    return _tables("receivers", "receiver classes", value, ReceiverClass, ("count", "sigma_toa"),
                   lambda c: ReceiverClass(**{k: (_as_float(k, v) if k in ("sigma_toa", "clock_std", "clock_drift_std")
                                                  else v) for k, v in c.items()}))


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """A dataclass's dict with its tuples of points as lists (TOML-friendly)."""
    return {k: [list(p) if isinstance(p, tuple) else p for p in v] if isinstance(v, tuple) else v
            for k, v in d.items()}


def _emitter_specs(value: Any) -> tuple[EmitterSpec, ...]:
    """``extra_emitters`` as a tuple of :class:`EmitterSpec` (:func:`_tables`)."""
    return _tables("extra_emitters", "emitters", value, EmitterSpec, ("waypoints",), lambda c: EmitterSpec(**c))


def toml_value(v: Any) -> str:
    """One value as TOML (bools, ints, floats with inf, strings, lists)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")
