"""The trainer: determinism, vmap equivalence, metric layout, the ablation switches, the
training pass replaying the rollout, and seeds looped or sharded over (fake) devices. The
methods and options: tests/test_methods.py."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_train import TINY, tiny

from irat_jax import ABLATIONS, make_train, preset

ROOT = Path(__file__).resolve().parents[1]

def leaves_equal(a, b):
    return all(bool(jnp.array_equal(x, y)) for x, y in
               zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


@pytest.fixture(scope="module")
def irat():
    """(config, trainer, jitted train) of tiny continuous-Spread IRAT, compiled once."""
    config = tiny()
    trainer = make_train(config)
    hyper = config.hyper()
    jitted = jax.jit(trainer.train)
    # always called with an explicit Hyper, so every test shares one compiled program
    return config, trainer, lambda key, h=hyper: jitted(key, h)


def test_same_key_bitwise_identical(irat):
    _, _, train = irat
    _, m1 = train(jax.random.key(3))
    _, m2 = train(jax.random.key(3))
    assert leaves_equal(m1, m2)
    _, m3 = train(jax.random.key(4))
    assert not leaves_equal(m1["train"], m3["train"])


def test_vmap_equals_one_seed_at_a_time(irat):
    _, trainer, train = irat
    from irat_jax.parallel import train_many

    keys = jax.random.split(jax.random.key(7), 3)
    # the GPU layout: the seeds vmapped inside one device
    _, batched = train_many(trainer, keys, devices=jax.devices()[:1], layout="vmap")
    for i in range(3):
        _, single = train(keys[i])
        for (path, b), s in zip(jax.tree_util.tree_leaves_with_path(batched),
                                jax.tree.leaves(single), strict=True):
            # batched and unbatched matmuls may round differently in the last bits
            np.testing.assert_allclose(b[i], s, rtol=1e-4, atol=1e-5,
                                       err_msg=jax.tree_util.keystr(path))


def test_metric_layout_and_values(irat):
    config, _, train = irat
    _, m = train(jax.random.key(0))
    assert config.n_updates == 4 and config.n_evals == 2
    for name in ("pi_I/surrogate", "pi_I/sigma", "pi_I/kl", "pi_I/entropy", "pi_I/ppo_clip_frac",
                 "pi_I/icp_active_frac", "pi_T/surrogate", "pi_T/rho", "pi_T/kl",
                 "pi_T/clip_frac", "value/individual", "value/team", "coef/xi", "coef/alpha",
                 "coef/beta", "coef/ent", "train/team_return", "grad_norm/pi_T"):
        assert m["train"][name].shape == (4,), name
    for name in ("eval/team_return", "eval/team_return_individual_policy",
                 "eval/exp_individual_reward", "eval/exp_individual_reward_individual_policy"):
        assert m["eval"][name].shape == (3,), name
    for leaf in jax.tree.leaves(m):
        assert bool(jnp.all(jnp.isfinite(leaf)))
    # the schedules in the metrics are the pure functions of the update index
    xi = m["train"]["coef/xi"]
    np.testing.assert_allclose(xi, 3.0 - 2.5 * np.arange(4) / 10_000, rtol=1e-6)
    np.testing.assert_allclose(
        m["eval"]["eval/exp_individual_reward"], np.exp(m["eval"]["eval/individual_reward"]),
        rtol=1e-5)
    # Spread's individual reward is minus a distance: never positive
    assert bool(jnp.all(m["eval"]["eval/individual_reward"] <= 0))
    # pi_T starts as a copy of pi_I: on the first epoch of update 0 sigma and rho are exactly 1,
    # and the two policies' first evaluations coincide (same actions, common random numbers)
    np.testing.assert_allclose(m["eval"]["eval/team_return"][0],
                               m["eval"]["eval/team_return_individual_policy"][0])


def test_ablation_switches_share_one_program(irat):
    """Each IRAT ablation is the IRAT program with traced 0/1 switches; terms that are off
    contribute exactly nothing."""
    _, _, train = irat
    key = jax.random.key(11)
    for name in ABLATIONS:
        hyper = tiny(method=name).hyper()
        _, m = train(key, hyper)
        t = m["train"]
        method = tiny(method=name).method_spec
        if not method.ikl:
            assert bool(jnp.all(t["pi_I/kl_term"] == 0)), name
        else:
            np.testing.assert_allclose(t["pi_I/kl_term"], t["coef/alpha"] * t["pi_I/kl"],
                                       rtol=1e-5, err_msg=name)
        if not method.tkl:
            assert bool(jnp.all(t["pi_T/kl_term"] == 0)), name
        else:
            np.testing.assert_allclose(t["pi_T/kl_term"], t["coef/beta"] * t["pi_T/kl"],
                                       rtol=1e-5, err_msg=name)
        if not method.icp:
            assert bool(jnp.all(t["pi_I/icp_active_frac"] == 0)), name
        if not method.tcp:
            assert bool(jnp.all(t["pi_T/tcp_active_frac"] == 0)), name


@pytest.mark.parametrize("scenario,method", [
    ("predator_prey", "irat"),
    # the local-observation critic's path; slow only to keep the default suite near 9 min
    pytest.param("attack", "multi_critic", marks=pytest.mark.slow),
])
def test_training_sequences_replay_the_rollout(scenario, method):
    """With the rollout's parameters, the training forward pass over the chunked batch gives
    back, at every step, the distributions and values the rollout stored. The layout makes
    this a real test: 2 envs x 7 steps in chunks of 3, so chunks run from one env into the
    next and the last is padded; episodes of 5 steps end inside a rollout; the second rollout
    starts mid-episode, so its GRUs must restart from stored, non-zero states. Global-state
    critics (IRAT, stacked) and a local-observation critic (Multi-Critic) are both covered."""
    T, E, L = 7, 2, 3
    # with the options whose forward pass differs (relu, a learned log-std, the reference
    # PopArt's frozen head) and truncation bootstrapped in the targets
    config = preset(scenario, "continuous", method, n_envs=E, rollout_len=T, chunk_len=L,
                    eval_every=1, total_steps=2 * E * T, env_overrides=(("max_steps", 5),),
                    same_init=False, activation="relu", log_std="learned",
                    value_norm="popart_reference", bootstrap_truncation=True)
    trainer = make_train(config)
    hyper = config.hyper()
    rs = trainer.init(jax.random.key(0))
    # distinct actors (same_init=False) and distinct critics, so that taking any state or
    # output of the wrong policy or critic shows
    critics = list(rs.params.critics)
    critics[-1] = jax.tree.map(lambda p: p * 1.1 + 0.01, critics[-1])
    rs = rs.replace(params=rs.params.replace(critics=tuple(critics)))
    rollout, targets_of = jax.jit(trainer._rollout), jax.jit(trainer._targets)
    for _ in range(2):  # the second rollout is checked
        params = rs.params
        rs, traj, _ = rollout(rs)
        rs_after, targets, _ = targets_of(rs, traj, hyper)
    assert bool(jnp.any(traj.start[1:])), "an episode should start inside the rollout"
    seq = jax.jit(trainer._batch)(traj, targets)
    dist = jax.jit(trainer._actor_dists)(params.actors, seq)
    values = jax.jit(trainer._critic_values)(params.critics, seq)
    assert config.n_sequences == 5 and seq["valid"].shape == (L, 5)

    N, K = trainer.n_agents, trainer.K
    stored_dist = [np.asarray(x).reshape(T, K, E, N, -1) for x in jax.tree.leaves(traj.dist)]
    got_dist = [np.asarray(x) for x in jax.tree.leaves(dist)]  # [K, L, S, N, A]
    for i, local in enumerate(trainer.critic_local):
        stored = np.asarray(traj.values[i]).reshape(T, E, N if local else 1)
        for e in range(E):
            for t in range(T):
                s_, l_ = divmod(e * T + t, L)  # env after env, cut every L steps
                assert float(seq["valid"][l_, s_]) == 1.0
                np.testing.assert_allclose(np.asarray(values[i])[l_, s_],
                                           np.broadcast_to(stored[t, e], (N,)), atol=1e-5)
                if i == 0:
                    for got, want in zip(got_dist, stored_dist, strict=True):
                        np.testing.assert_allclose(got[:, l_, s_], want[t, :, e], atol=1e-5)
    assert float(seq["valid"][2, 4]) == 0.0  # the one padded step
    # the check has teeth: the second rollout's first states are not zero, and differ
    # between the actors and between the critics
    assert float(jnp.abs(traj.actor_h[0]).max()) > 1e-3
    if trainer.K == 2:
        assert float(jnp.abs(traj.actor_h[0, 0] - traj.actor_h[0, 1]).max()) > 1e-3
    if traj.values[0].shape == traj.values[-1].shape:  # two global-state critics
        assert float(jnp.abs(traj.values[0] - traj.values[-1]).max()) > 1e-3


def test_bad_config_errors_name_the_choices():
    with pytest.raises(ValueError, match="valid methods: irat"):
        preset("spread", method="nope")
    with pytest.raises(ValueError, match="unknown config field.*'xi_stop'"):
        preset("spread", xi_stop=1.0)
    with pytest.raises(ValueError, match="valid scenarios"):
        preset("nowhere")
    with pytest.raises(ValueError, match="shorter than one evaluation interval"):
        preset("spread", total_steps=10)
    with pytest.raises(ValueError, match=r"xi\.end must be >= 0"):
        preset("spread", **{"xi.end": -1.0})
    with pytest.raises(ValueError, match="action='hover' is not valid for 'spread'"):
        preset("spread", "hover")


SHARDED = textwrap.dedent("""
    import jax, jax.numpy as jnp, numpy as np
    from irat_jax import make_train, preset
    from irat_jax.parallel import train_many
    assert jax.device_count() == 4, jax.devices()
    config = preset("spread", "continuous", "ir", **{tiny})  # the smallest program
    trainer = make_train(config)
    keys = jax.random.split(jax.random.key(2), 4)
    _, sharded = train_many(trainer, keys)  # auto layout: seeds looped in each CPU device
    _, single = train_many(trainer, keys, devices=jax.devices()[:1])
    leaf = sharded["eval"]["eval/team_return"]
    assert len(leaf.sharding.device_set) == 4, leaf.sharding
    for a, b in zip(jax.tree.leaves(sharded), jax.tree.leaves(single), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # looped: the same program
    # a sweep point per seed: hyper leaves batched too (the same program)
    hyper = jax.tree.map(lambda x: jnp.full((4,), x), config.hyper())
    hyper = hyper.replace(lr=jnp.array([1e-4, 3e-4, 1e-3, 3e-3]))
    _, swept = train_many(trainer, keys, hyper)
    assert swept["train"]["pi_I/surrogate"].shape == (4, config.n_updates)
    print("OK")
""")


def test_layouts_agree_and_auto_picks_map_on_cpu(irat):
    """Seeds looped (``lax.map``, the CPU layout) inside a device give each seed's own run,
    bitwise (the vmapped layout: test_vmap_equals_one_seed_at_a_time)."""
    from irat_jax.parallel import resolve_layout, train_many

    config, trainer, train = irat
    assert resolve_layout("auto", jax.devices("cpu")) == "map"
    with pytest.raises(ValueError, match="valid layouts: auto, vmap, map"):
        resolve_layout("pmap", jax.devices())
    keys = jax.random.split(jax.random.key(5), 2)
    one = jax.devices()[:1]
    _, looped = train_many(trainer, keys, devices=one, layout="map")
    for i in range(2):
        alone = train(keys[i])[1]
        for a, c in zip(jax.tree.leaves(looped), jax.tree.leaves(alone), strict=True):
            np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(c))


@pytest.mark.slow  # a 4-device subprocess; the 2-device layouts test stays in the default suite
def test_seeds_sharded_over_four_devices_match_one_device():
    # the session's XLA flags, with 4 host devices in place of the count that importing
    # experiments may have set
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS=" ".join([*flags, "--xla_force_host_platform_device_count=4"]))
    code = SHARDED.replace("{tiny}", repr(TINY))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=540)
    assert out.returncode == 0 and "OK" in out.stdout, out.stderr[-3000:]
