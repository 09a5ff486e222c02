"""Table B.5's grouped network and the trainer on football: the per-group first layer, the
critic's shared encoding of every agent, and the evaluation's per-game counts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from irat_jax import make_train, preset
from irat_jax.networks import GROUP_UNITS, GroupedTrunk

GROUPS = envs.REGISTRY["football"].obs_groups
OBS = GROUPS[-1][2]


NET = GroupedTrunk(GROUPS, layers=())  # the first layer alone: ReLU of the 14 codes
APPLY = jax.jit(lambda params, x: NET.apply(params, jnp.zeros((x.shape[0], 1)), x, None)[1])


INIT = jax.jit(lambda x: NET.init(jax.random.key(0), jnp.zeros((x.shape[0], 1)), x, None))


def _codes(x, params=None):
    params = INIT(x[:, :OBS]) if params is None else params
    return APPLY(params, x), params


def test_each_group_has_its_own_layer_of_table_b5_width():
    x = jax.random.normal(jax.random.key(1), (3, OBS))
    y, params = _codes(x)
    assert sum(GROUP_UNITS) == 5 * 16 + 5 * 32 + 16 + 32 + 64 + 32  # table B.5: 384
    assert y.shape == (3, 384)
    for (name, a, b), units in zip(GROUPS, GROUP_UNITS, strict=True):
        assert params["params"][f"group_{name}"]["kernel"].shape == (b - a, units)
    # A change inside one group moves only that group's codes.
    edges = np.cumsum((0,) + GROUP_UNITS)
    for k, (_, a, b) in enumerate(GROUPS):
        y2, _ = _codes(x.at[:, a:b].add(1.0), params)
        moved = np.flatnonzero(np.abs(np.asarray(y2 - y)).max(0) > 0)
        assert moved.size and moved.min() >= edges[k] and moved.max() < edges[k + 1], k


def test_a_critic_input_encodes_every_agent_with_the_same_layers():
    """Four observations side by side give the four agents' codes side by side."""
    obs = jax.random.normal(jax.random.key(2), (5, 4, OBS))
    _, params = _codes(obs[:, 0])
    joint, _ = _codes(obs.reshape(5, 4 * OBS), params)
    apart = jnp.concatenate([_codes(obs[:, i], params)[0] for i in range(4)], axis=-1)
    np.testing.assert_allclose(joint, apart, rtol=1e-6, atol=1e-6)


def test_groups_network_needs_an_env_with_groups():
    with pytest.raises(ValueError, match="network='groups'.*valid: network='gru'"):
        preset("spread", "continuous", network="groups")
    with pytest.raises(ValueError, match="network='mlp' is not valid; choose one of: gru, groups"):
        preset("football", network="mlp")


@pytest.mark.slow  # about 30 s to compile; keeps the default suite near 10 minutes
def test_football_trains_and_the_evaluation_counts_goals_per_game():
    config = preset("football", method="ir", n_envs=2, rollout_len=16, chunk_len=8,
                    n_minibatches=2, epochs=1, eval_every=1, total_steps=2 * 32,
                    eval_envs=2, eval_steps=400)
    _, m = jax.jit(make_train(config).train)(jax.random.key(3))
    for path, leaf in jax.tree_util.tree_leaves_with_path(m):
        assert bool(jnp.all(jnp.isfinite(leaf))), jax.tree_util.keystr(path)
    ev = {k: np.asarray(v) for k, v in m["eval"].items()}
    scale = envs.make("football")[1].reward_scale
    for suffix in ("", "_individual_policy"):
        # Team reward is reward_scale per goal, so the return per game is scale x goals.
        np.testing.assert_allclose(ev["eval/team_return" + suffix],
                                   scale * ev["eval/goals" + suffix], rtol=1e-6)
        for k in ("goals", "shots", "passes", "tackles"):
            assert ev[f"eval/{k}{suffix}"].shape == (3,) and ev[f"eval/{k}{suffix}"].min() >= 0
