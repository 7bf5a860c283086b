"""Reference policies: heuristics, optimisers and the screening + improved-PSO planner."""

from .heuristics import AltitudeSpreadHeuristic, HoldPolicy, RandomPolicy
from .methods import Method
from .planning import Plan, plan
from .policy import ObservationPolicy, Policy, bearing_to, steer, wrap_angle
from .shield import Shielded

__all__ = ["AltitudeSpreadHeuristic", "HoldPolicy", "RandomPolicy", "Policy", "ObservationPolicy", "Shielded",
           "bearing_to", "steer", "wrap_angle", "Plan", "plan", "Method"]
