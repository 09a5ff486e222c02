"""irat-jax: IRAT (Individual Reward Assisted Team Policy Learning, ICML 2022) in JAX.

    from irat_jax import preset, make_train
    trainer = make_train(preset("attack", total_steps=100_000))
    state, metrics = jax.jit(jax.vmap(trainer.train))(jax.random.split(key, 4))
"""

from irat_jax.config import ABLATIONS, BASELINES, METHODS, Hyper, TrainConfig, preset
from irat_jax.train import Trainer, make_train

__all__ = ["ABLATIONS", "BASELINES", "METHODS", "Hyper", "TrainConfig", "Trainer", "make_train",
           "preset"]
