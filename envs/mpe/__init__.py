"""Pure-JAX particle-world (MPE) scenarios of the IRAT paper."""

from envs.mpe.attack import Attack, AttackParams
from envs.mpe.predator_prey import PredatorPrey, PredatorPreyParams, PredatorPreyPositive
from envs.mpe.spread import Spread, SpreadParams

__all__ = [
    "Attack",
    "AttackParams",
    "PredatorPrey",
    "PredatorPreyParams",
    "PredatorPreyPositive",
    "Spread",
    "SpreadParams",
]
