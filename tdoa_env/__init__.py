"""tdoa-swarm: a UAV swarm with TDOA receivers localising a moving radio emitter.

The numpy core (:mod:`tdoa_env.core`) is re-exported here.
"""

from .core import *  # noqa: F403
from .core import __all__ as _core_all

__version__ = "0.1.0"
__all__ = list(_core_all)
