"""The methods in the trainer: each baseline trains on its own reward, IR/TR/RS's gradient
against a PPO written here from scratch, PopArt in the loop, every scenario, action type and
option, and a block that does not depend on the budget."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_train import tiny

from irat_jax import BASELINES, make_train
from irat_jax.schedules import coefficients


@pytest.fixture(scope="module")
def single_critic():
    """IR, TR, RS and Transfer are one program: the reward is chosen by a traced index."""
    trainer = make_train(tiny("attack", "discrete", "ir"))
    return jax.jit(trainer.train)


@pytest.fixture(scope="module")
def ir_parts():
    """The single-critic trainer (IR, TR and RS are one program: the method enters through
    hyper) and its parts, each jitted once for the tests that take a rollout apart."""
    trainer = make_train(tiny("attack", "discrete", "ir", rs_weight=0.5))
    names = ("_rollout", "_targets", "_values", "_batch", "_grads")
    return trainer, types.SimpleNamespace(**{n: jax.jit(getattr(trainer, n)) for n in names})


@pytest.mark.parametrize("method", [m for m in BASELINES if m != "irat"])
def test_baselines_run_and_use_their_rewards(method, single_critic):
    config = tiny("attack", "discrete", method, transfer_switch=0.5, rs_weight=0.5)
    if method in ("multi_critic", "pcgrad"):
        _, m = jax.jit(make_train(config).train)(jax.random.key(0))
    else:
        _, m = single_critic(jax.random.key(0), config.hyper())
    for path, leaf in jax.tree_util.tree_leaves_with_path(m):
        assert bool(jnp.all(jnp.isfinite(leaf))), (method, jax.tree_util.keystr(path))
    t = m["train"]
    w_i, w_t = np.asarray(t["critic0/w_individual"]), np.asarray(t["critic0/w_team"])
    expected = {
        "ir": ([1, 1, 1, 1], [0, 0, 0, 0]),
        "tr": ([0, 0, 0, 0], [1, 1, 1, 1]),
        "rs": ([1, 1, 1, 1], [0.5, 0.5, 0.5, 0.5]),
        "transfer": ([1, 1, 0, 0], [0, 0, 1, 1]),  # switch at update round(0.5 * 4) = 2
        "multi_critic": ([1, 1, 1, 1], [0, 0, 0, 0]),
        "pcgrad": ([1, 1, 1, 1], [0, 0, 0, 0]),
    }[method]
    np.testing.assert_allclose(w_i, expected[0], err_msg=method)
    np.testing.assert_allclose(w_t, expected[1], err_msg=method)
    if method in ("multi_critic", "pcgrad"):  # the second critic learns the team reward
        np.testing.assert_allclose(t["critic1/w_team"], 1.0)
        np.testing.assert_allclose(t["critic1/w_individual"], 0.0)
    # one actor: the "team policy" evaluated is the only policy
    np.testing.assert_allclose(m["eval"]["eval/team_return"],
                               m["eval"]["eval/team_return_individual_policy"])
    if method == "pcgrad":
        assert bool(jnp.all((t["pcgrad/conflict"] >= 0) & (t["pcgrad/conflict"] <= 1)))


def test_a_block_does_not_depend_on_the_budget():
    """``program_key`` leaves ``total_steps`` out, so that a run and its extension (or a
    shorter run of the same config) share one compiled block in ``experiments.loop``: the
    block of Transfer, whose switch depends on the budget, lowers to the same program for
    two budgets, and only its input ``transfer_update`` differs."""
    programs, switches = [], []
    for steps in (80, 160):
        config = tiny("attack", "discrete", "transfer", total_steps=steps)
        trainer = make_train(config)
        state = jax.eval_shape(trainer.init, jax.random.key(0))
        block = jax.jit(lambda s, h, t=trainer: t.run(s, h, 1))
        programs.append(block.lower(state, config.hyper()).as_text())
        switches.append(config.hyper().transfer_update)
    assert programs[0] == programs[1]
    assert switches == [2.0, 4.0]  # round(0.5 * 4), round(0.5 * 8)


def test_single_critic_methods_differ_only_in_reward(single_critic):
    """Same key, same program: IR and TR start identically and part as their rewards do."""
    key = jax.random.key(2)
    _, ir = single_critic(key, tiny("attack", "discrete", "ir").hyper())
    _, tr = single_critic(key, tiny("attack", "discrete", "tr").hyper())
    np.testing.assert_array_equal(ir["eval"]["eval/team_return"][0],
                                  tr["eval"]["eval/team_return"][0])
    assert not np.allclose(ir["train"]["value/reward"], tr["train"]["value/reward"])


@pytest.mark.parametrize(
    "scenario, action, method, options",
    [
        ("spread", "discrete", "irat", {"chunk_len": 0, "value_norm": "running"}),
        ("attack", "continuous", "irat", {"sigma_clip": "zero_to_xi", "kl_reduction": "mean",
                                          "value_norm": "none", "n_minibatches": 2}),
    ],
)
def test_every_scenario_action_and_option_runs(scenario, action, method, options):
    """Whole training runs stay finite with the remaining options. Predator-Prey with relu,
    a learned log-std, the reference PopArt and bootstrapped truncation: the replay test in
    tests/test_train.py; every method on every scenario: tests/test_slow.py."""
    config = tiny(scenario, action, method, **options)
    _, m = jax.jit(make_train(config).train)(jax.random.key(1))
    for path, leaf in jax.tree_util.tree_leaves_with_path(m):
        assert bool(jnp.all(jnp.isfinite(leaf))), jax.tree_util.keystr(path)


def test_popart_update_preserves_unnormalised_values(ir_parts):
    """After the statistics move, the rescaled head predicts the same raw values."""
    trainer, jitted = ir_parts
    rs = trainer.init(jax.random.key(0))
    # the first update moves the fresh statistics (mean 0, std 0.1) to the first returns'
    rs, traj, _ = jitted._rollout(rs)
    gs = trainer._global_state(rs.obs, rs.env_state)  # the critics' input, env.global_state
    _, _, raw_before = jitted._values(rs.params, rs.critic_h, rs.obs, gs, rs.start,
                                      rs.value_norms)
    rs2, _, _ = jitted._targets(rs, traj, trainer.config.hyper())
    moved = [abs(float(a.moments()[0] - b.moments()[0]))
             for a, b in zip(rs.value_norms, rs2.value_norms, strict=True)]
    assert trainer.config.value_norm == "popart" and min(moved) > 1e-2
    _, _, raw_after = jitted._values(rs2.params, rs.critic_h, rs.obs, gs, rs.start,
                                     rs2.value_norms)
    for b, a in zip(raw_before, raw_after, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)


def _gae_numpy(r, v, v_next, done, gamma, lam):
    adv, running = np.zeros_like(r), np.zeros_like(r[0])
    for t in reversed(range(r.shape[0])):
        running = r[t] + gamma * (1 - done[t]) * v_next[t] - v[t] + gamma * lam * (
            1 - done[t]) * running
        adv[t] = running
    return adv




@pytest.mark.parametrize("method", ["ir", "tr", "rs"])
def test_single_critic_gradients_equal_hand_built_ppo(method, ir_parts):
    """IR/TR/RS: the advantage is GAE of the right reward, and the actor gradient is that of a
    plain PPO-clip loss with entropy bonus written here from scratch."""
    import distrax

    config = tiny("attack", "discrete", method, rs_weight=0.5)
    trainer, jitted = ir_parts
    hyper = config.hyper()
    rs = trainer.init(jax.random.key(4))
    rs, traj, _ = jitted._rollout(rs)
    norm = rs.value_norms[0]
    rs2, targets, _ = jitted._targets(rs, traj, hyper)

    # --- the advantage by hand
    r_i, r_t = np.asarray(traj.reward_individual), np.asarray(traj.reward_team)[..., None]
    reward = {"ir": r_i, "tr": np.broadcast_to(r_t, r_i.shape), "rs": r_i + 0.5 * r_t}[method]
    mean, std = (float(x) for x in norm.moments())
    raw = np.asarray(traj.values[0]) * std + mean  # [T, E], one value per env
    gs = trainer._global_state(rs.obs, rs.env_state)
    _, _, last = jitted._values(rs.params, rs.critic_h, rs.obs, gs, rs.start,
                                          rs.value_norms)
    v_next = np.concatenate([raw[1:], np.asarray(last[0])[None]], 0)
    done = np.asarray(traj.terminated | traj.truncated, np.float32)[..., None]
    N = trainer.n_agents
    adv = _gae_numpy(reward, np.repeat(raw[..., None], N, -1), np.repeat(v_next[..., None], N, -1),
                     done, config.gamma, config.gae_lambda)
    adv = (adv - adv.mean()) / (adv.std() + 1e-5)
    np.testing.assert_allclose(targets[0]["adv"], adv, rtol=1e-4, atol=1e-4)

    # --- the actor gradient by hand, on the whole rollout as one minibatch
    mb = jitted._batch(traj, targets)
    coef = coefficients(hyper, rs2.update)
    grads, _ = jitted._grads(rs2.params, mb, coef, hyper)

    def ppo_loss(actor_params):
        L, S = mb["valid"].shape
        _, dist = trainer.actor.apply(actor_params, jnp.zeros((S * N, config.hidden)),
                                      mb["obs"].reshape(L, S * N, -1),
                                      jnp.repeat(mb["reset"], N, axis=1),
                                      mb["per_actor"]["h"][0].reshape(L, S * N, -1))
        d = distrax.Categorical(logits=dist.a.reshape(L, S, N, -1))
        ratio = jnp.exp(d.log_prob(mb["action"]) - mb["per_actor"]["logp"][0])
        a = mb["targets"][0]["adv"]
        surrogate = jnp.minimum(ratio * a, jnp.clip(ratio, 0.8, 1.2) * a)
        w = jnp.broadcast_to(mb["valid"][..., None], a.shape)
        m = lambda x: jnp.sum(x * w) / jnp.sum(w)
        return -m(surrogate) - coef.ent * m(d.entropy())

    one = jax.tree.map(lambda x: x[0], rs2.params.actors)
    want = jax.grad(ppo_loss)(one)
    got = jax.tree.map(lambda x: x[0], grads.actors)
    for (path, g), w in zip(jax.tree_util.tree_leaves_with_path(got), jax.tree.leaves(want),
                            strict=True):
        np.testing.assert_allclose(g, w, rtol=2e-3, atol=1e-6, err_msg=jax.tree_util.keystr(path))
