"""Reference policies: heuristics, optimisers and the screening + improved-PSO planner."""

from .heuristics import AltitudeSpreadHeuristic, HoldPolicy, RandomPolicy
from .policy import Policy, bearing_to, steer, wrap_angle

__all__ = ["AltitudeSpreadHeuristic", "HoldPolicy", "RandomPolicy", "Policy", "bearing_to", "steer", "wrap_angle"]
