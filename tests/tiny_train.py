"""The tiny training budget the trainer tests share."""

from irat_jax import preset

# 2 envs x 10 steps, 2 epochs, 4 updates, evaluations after updates 2 and 4.
TINY = dict(n_envs=2, rollout_len=10, epochs=2, eval_every=2, total_steps=2 * 10 * 4,
            eval_envs=2, eval_steps=10, chunk_len=5)


def tiny(scenario="spread", action="continuous", method="irat", **kw):
    return preset(scenario, action, method, **{**TINY, **kw})
