"""Slow checks, run on purpose: ``python -m pytest -m slow``.

* learning: on a small budget IRAT must improve what it optimises, which a broken update
  (wrong advantage sign, wrong ratio, detached loss) would not;
* every method x scenario x action type compiles and runs a few updates with finite metrics.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from irat_jax import METHODS, make_train, preset
from irat_jax.parallel import train_many

pytestmark = pytest.mark.slow


def test_irat_learns_spread_within_a_few_minutes():
    # 4 seeds x 100k steps, schedules scaled to the run
    config = preset("spread", total_steps=100_000, eval_every=50, scale_schedules=True)
    trainer = make_train(config)
    _, m = train_many(trainer, jax.random.split(jax.random.key(0), 4))
    ev = {k: np.asarray(v) for k, v in m["eval"].items()}
    start = ev["eval/individual_reward_individual_policy"][:, 0].mean()
    end = ev["eval/individual_reward_individual_policy"][:, -2:].mean()
    # pi_I optimises the dense individual reward (minus the distance to the nearest
    # unvisited landmark): it must get clearly closer
    assert end > start + 0.1, (start, end)
    # pi_T, trained off-policy on the team reward, must beat its own random start
    team0 = ev["eval/team_return"][:, 0].mean()
    team1 = ev["eval/team_return"][:, -2:].mean()
    assert team1 > team0, (team0, team1)


TINY = dict(n_envs=2, rollout_len=10, epochs=1, eval_every=1, total_steps=2 * 10 * 2,
            eval_envs=2, eval_steps=10, chunk_len=5)
PROGRAMS = ("irat", "ir", "multi_critic", "pcgrad")  # every method is one of these programs


@pytest.mark.parametrize("scenario", sorted(envs.REGISTRY))
@pytest.mark.parametrize("action", ["continuous", "discrete"])
def test_every_method_scenario_action(scenario, action):
    if action not in envs.REGISTRY[scenario].supported_actions:
        pytest.skip(f"{scenario} has no {action} actions")
    if scenario == "multiwalker" or scenario.startswith("smax"):
        tiny = dict(TINY, rollout_len=20, eval_steps=20)
    else:
        tiny = TINY
    for program in PROGRAMS:
        trainer = make_train(preset(scenario, action, program, **tiny))
        train = jax.jit(jax.vmap(trainer.train))
        keys = jax.random.split(jax.random.key(0), 2)
        spec = METHODS[program]
        members = [m for m, s in METHODS.items()
                   if s.objective == spec.objective and len(s.critics) == len(spec.critics)]
        for name in members:
            h = preset(scenario, action, name, **tiny).hyper()
            hyper = jax.tree.map(lambda x: jnp.full((2,), x), h)
            _, metrics = train(keys, hyper)
            for path, leaf in jax.tree_util.tree_leaves_with_path(metrics):
                assert bool(jnp.all(jnp.isfinite(leaf))), (scenario, action, name,
                                                           jax.tree_util.keystr(path))
