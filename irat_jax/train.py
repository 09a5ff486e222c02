"""The trainer: ``make_train(config)`` builds one jit-compilable program for any method.

    trainer = make_train(config)
    state, metrics = jax.jit(trainer.train)(key)            # one seed, config's values
    state, metrics = jax.jit(jax.vmap(trainer.train))(keys)  # many seeds, one program
    state, metrics = jax.jit(trainer.train)(key, hyper)     # other traced values (Hyper)

One update (``_update``) is: a rollout of ``rollout_len`` steps in ``n_envs`` environments with
the behaviour policy (pi_I for IRAT); GAE for every critic's reward stream; value-normaliser
update; ``epochs`` passes over ``n_minibatches`` minibatches of recurrent chunks, each one
gradient step on every network. ``eval_every`` updates form a block that ends with a
deterministic evaluation of both policies; the whole run is a ``lax.scan`` over blocks.

The two actors of IRAT read the same observations, so their parameters are stacked on a
leading axis and applied with ``vmap`` (one batched matmul instead of two). A centralised
critic without agent id gives every agent of an environment the same value, so it runs once
per environment rather than once per agent. Neither changes the mathematics.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

import envs
from irat_jax import advantages as adv_lib
from irat_jax import losses
from irat_jax import networks as nets
from irat_jax.config import Hyper, TrainConfig
from irat_jax.pcgrad import pcgrad_sum
from irat_jax.schedules import coefficients

# The actors' order on their stacked axis: the behaviour policy pi_I first, then IRAT's team
# policy pi_T. Single-actor methods have pi_I alone.
PI_I, PI_T = 0, 1


@struct.dataclass
class Params:
    actors: Any  # stacked on a leading axis: [n_actors, ...]
    critics: tuple  # one parameter tree per critic


@struct.dataclass
class EpisodeStats:
    team_return: jax.Array  # [E] running sums of the episode in progress
    individual_return: jax.Array  # [E]
    length: jax.Array  # [E]


@struct.dataclass
class RunnerState:
    params: Params
    opt_state: Any
    value_norms: tuple  # one ValueNorm per critic
    env_state: Any
    obs: jax.Array  # [E, N, O]
    start: jax.Array  # [E]: obs is the first of an episode
    actor_h: jax.Array  # [K, E*N, H]
    critic_h: tuple  # per critic [E, H] (global input) or [E*N, H] (local input)
    episodes: EpisodeStats
    update: jax.Array
    key: jax.Array


@struct.dataclass
class Transition:
    obs: jax.Array
    # [E, state_dim]: env.global_state, the global critics' input; None when the env's
    # global state is a function of the observations alone (recomputed from ``obs``)
    global_state: jax.Array | None
    mask: jax.Array | None  # [E, N, A] available actions; None without env masks
    start: jax.Array
    actor_h: jax.Array
    critic_h: tuple
    action: jax.Array
    logp: jax.Array  # [K, E*N]: log-prob of the action under every actor at rollout time
    dist: nets.DistParams  # [K, E*N, A]
    values: tuple  # per critic, normalised, [rows]
    final_values: tuple  # per critic, value of the episode's final obs (bootstrap only)
    reward_individual: jax.Array  # [E, N]
    reward_team: jax.Array  # [E]
    terminated: jax.Array
    truncated: jax.Array


class Trainer:
    """Built by :func:`make_train`; its methods are pure and jit/vmap-able."""

    def __init__(self, config: TrainConfig, env=None, env_params=None):
        self.config = c = config
        self.method = m = config.method_spec
        if env is None:
            env, env_params = envs.make(c.scenario, action=c.action, **dict(c.env_overrides))
        elif env_params is None:
            env_params = env.default_params()
        self.env_params = env_params
        self.env = envs.AutoReset(env)
        self.n_agents, self.obs_dim = env.n_agents, env.obs_dim
        self.state_dim = env.state_dim
        self.discrete = env.discrete
        self.masked = bool(env.has_action_mask)
        # The default hook reads only the observations: then the global state is not stored
        # in the rollout but recomputed from the stored observations by the same hook.
        self.state_from_obs = bool(env.global_state_from_obs)
        self.K = m.n_actors
        self.streams = m.critics
        self.critic_local = m.critic_local  # per critic: local observation or global state
        groups = env.obs_groups if c.network == "groups" else None
        self.actor = nets.Actor(env.action_dim, env.discrete, c.hidden, c.activation, c.log_std,
                                groups)
        self.critic = nets.Critic(c.hidden, c.activation, groups)
        self.eval_counts = tuple(env.eval_counts)
        self.optimizer = optax.scale_by_adam(eps=c.adam_eps)
        # the authors' PopArt: frozen heads, moments updated per minibatch (advantages.py)
        self.reference_popart = c.value_norm == "popart_reference"
        self.team_actor = PI_T if self.K == 2 else PI_I  # the policy of the team objective

    # ------------------------------------------------------------------ helpers
    def _critic_rows(self, local: bool, n_env: int) -> int:
        return n_env * self.n_agents if local else n_env

    def _critic_input(self, obs, global_state, local: bool):
        """Critic input ``[rows, F]``: ``obs [E, N, O]`` per agent (local) or the env's
        ``global_state [E, state_dim]``."""
        if local:
            return obs.reshape((-1, self.obs_dim))
        return global_state

    def _global_state(self, obs, env_state):
        """``[E, state_dim]`` through the env's hook, so that an env which defines its own
        global state is never bypassed."""
        return jax.vmap(self.env.global_state)(obs, env_state)

    def _mask(self, env_state):
        """``[E, N, A]`` available actions of a batch of envs, or None without env masks."""
        if not self.masked:
            return None
        return jax.vmap(self.env.action_mask, in_axes=(0, None))(env_state, self.env_params)

    @staticmethod
    def _masked(dist, mask):
        """Unavailable discrete actions get no probability (sampling, log-probs, entropy and
        KL all read the masked logits). ``dist`` has a leading actor (or time) axis, then the
        mask's rows with each env's agents adjacent; None leaves ``dist`` as it is."""
        if mask is None:
            return dist
        return nets.mask_logits(dist, mask.reshape(dist.a.shape[1:]))

    def _critic_start(self, start, local: bool):
        """Episode-start flags ``[..., E]`` -> ``[..., rows]``."""
        if local:
            return jnp.repeat(start, self.n_agents, axis=-1)
        return start

    def _per_agent(self, x, local: bool):
        """Critic output ``[..., rows]`` -> ``[..., E, N]``."""
        if local:
            return x.reshape(x.shape[:-1] + (-1, self.n_agents))
        return jnp.broadcast_to(x[..., None], x.shape + (self.n_agents,))

    def _apply_actors(self, actor_params, h, x, start):
        """All actors on the same inputs: ``x [T, B, O]`` -> ``h [K, B, H]``,
        dist ``[K, T, B, A]``."""
        return jax.vmap(self.actor.apply, in_axes=(0, 0, None, None))(actor_params, h, x, start)

    def _apply_critics(self, critic_params, inputs):
        """Every critic on its ``(h0, x, start[, h_reset])``: lists of final states and values.
        The critics that read the global state share ``x`` and ``start``, so they are stacked
        and applied with one ``vmap`` (one time loop instead of one per critic), like the
        actors."""
        n = len(critic_params)
        hs, vs = [None] * n, [None] * n
        shared = [i for i, local in enumerate(self.critic_local) if not local]
        if len(shared) > 1:
            stack = lambda *x: jnp.stack(x)
            own = [inputs[i][:1] + inputs[i][3:] for i in shared]  # per-critic states
            h, v = jax.vmap(
                lambda p, h0, x, st, *hr: self.critic.apply(p, h0, x, st, *hr),
                in_axes=(0, 0, None, None) + (0,) * (len(own[0]) - 1),
            )(jax.tree.map(stack, *(critic_params[i] for i in shared)),
              jnp.stack([o[0] for o in own]), *inputs[shared[0]][1:3],
              *(jnp.stack(x) for x in list(zip(*own, strict=True))[1:]))
            for j, i in enumerate(shared):
                hs[i], vs[i] = h[j], v[j]
        for i in range(n):
            if vs[i] is None:
                hs[i], vs[i] = self.critic.apply(critic_params[i], *inputs[i])
        return hs, vs

    # ------------------------------------------------------------------ init
    def init(self, key) -> RunnerState:
        c = self.config
        key, k_actor, k_actor2, k_env, *k_critics = jax.random.split(key, 5 + len(self.streams))
        n_rows = c.n_envs * self.n_agents
        dummy_h = jnp.zeros((1, c.hidden))
        dummy_start = jnp.zeros((1, 1), bool)
        actor_init = lambda k: self.actor.init(
            k, dummy_h, jnp.zeros((1, 1, self.obs_dim)), dummy_start
        )
        if self.K == 2 and not c.same_init:
            actors = jax.vmap(actor_init)(jnp.stack([k_actor, k_actor2]))
        else:
            one = actor_init(k_actor)
            actors = jax.tree.map(lambda p: jnp.stack([p] * self.K), one)
        critics = []
        for i, local in enumerate(self.critic_local):
            width = self.obs_dim if local else self.state_dim
            # IRAT's two critics start identical (the reference deep-copies the policy).
            k = k_critics[0] if (self.K == 2 and c.same_init) else k_critics[i]
            critics.append(self.critic.init(k, dummy_h, jnp.zeros((1, 1, width)), dummy_start))
        params = Params(actors=actors, critics=tuple(critics))
        obs, env_state = jax.vmap(self.env.reset, in_axes=(0, None))(
            jax.random.split(k_env, c.n_envs), self.env_params
        )
        zeros_e = jnp.zeros((c.n_envs,))
        return RunnerState(
            params=params,
            opt_state=self.optimizer.init(params),
            value_norms=tuple(adv_lib.ValueNorm.create() for _ in self.streams),
            env_state=env_state,
            obs=obs,
            start=jnp.ones((c.n_envs,), bool),
            actor_h=jnp.zeros((self.K, n_rows, c.hidden)),
            critic_h=tuple(
                jnp.zeros((self._critic_rows(lc, c.n_envs), c.hidden)) for lc in self.critic_local
            ),
            episodes=EpisodeStats(zeros_e, zeros_e, zeros_e),
            update=jnp.int32(0),
            key=key,
        )

    # ------------------------------------------------------------------ rollout
    def _values(self, params, critic_h, obs, global_state, start, norms):
        """One critic step for every critic: new hidden states, normalised and raw values."""
        hs, vs = self._apply_critics(params.critics, [
            (critic_h[i], self._critic_input(obs, global_state, local)[None],
             self._critic_start(start, local)[None])
            for i, local in enumerate(self.critic_local)
        ])
        vs = [v[0] for v in vs]
        raw = [adv_lib.denormalize(norms[i], v, self.config.value_norm) for i, v in enumerate(vs)]
        return tuple(hs), tuple(vs), tuple(raw)

    def _rollout(self, rs: RunnerState):
        c = self.config
        E, N = c.n_envs, self.n_agents

        def step(rs: RunnerState, key):
            k_act, k_env = jax.random.split(key)
            p = rs.params
            start_rows = jnp.repeat(rs.start, N)
            global_state, mask = self._global_state(rs.obs, rs.env_state), self._mask(rs.env_state)
            actor_h, dist = self._apply_actors(
                p.actors, rs.actor_h, rs.obs.reshape(1, E * N, -1), start_rows[None]
            )
            dist = jax.tree.map(lambda x: x[:, 0], dist)  # [K, E*N, A]
            dist = self._masked(dist, mask)
            behaviour = jax.tree.map(lambda x: x[PI_I], dist)
            action = nets.sample(behaviour, k_act, self.discrete)
            logp = jax.vmap(nets.log_prob, in_axes=(0, None, None))(dist, action, self.discrete)
            critic_h, values, _ = self._values(p, rs.critic_h, rs.obs, global_state, rs.start,
                                               rs.value_norms)
            env_action = action.reshape((E, N) + action.shape[1:])
            obs, env_state, rew, done, info = jax.vmap(self.env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, E), rs.env_state, env_action, self.env_params
            )
            over = done.episode_over
            if c.bootstrap_truncation:
                _, final_values, _ = self._values(
                    p, critic_h, info["final_obs"], info["final_global_state"],
                    jnp.zeros_like(over), rs.value_norms
                )
            else:
                final_values = values
            ep = rs.episodes
            ep = EpisodeStats(
                ep.team_return + rew.team, ep.individual_return + rew.individual.mean(-1),
                ep.length + 1,
            )
            finished = (over, ep)
            keep = lambda x: jnp.where(over, 0.0, x)
            transition = Transition(
                obs=rs.obs, global_state=None if self.state_from_obs else global_state,
                mask=mask, start=rs.start,
                actor_h=rs.actor_h, critic_h=rs.critic_h,
                action=action, logp=logp, dist=dist, values=values, final_values=final_values,
                reward_individual=rew.individual, reward_team=rew.team,
                terminated=done.terminated, truncated=done.truncated,
            )
            rs = rs.replace(
                env_state=env_state, obs=obs, start=over, actor_h=actor_h, critic_h=critic_h,
                episodes=jax.tree.map(keep, ep),
            )
            return rs, (transition, finished)

        key, k_roll = jax.random.split(rs.key)
        rs = rs.replace(key=key)
        rs, (traj, (over, ep)) = jax.lax.scan(step, rs, jax.random.split(k_roll, c.rollout_len))
        n_done = jnp.sum(over)
        stats = {
            "train/episodes": n_done.astype(jnp.float32),
            "train/team_return": jnp.sum(jnp.where(over, ep.team_return, 0.0))
            / jnp.maximum(n_done, 1),
            "train/individual_reward": jnp.mean(traj.reward_individual),
            "train/team_reward": jnp.mean(traj.reward_team),
        }
        return rs, traj, stats

    # ------------------------------------------------------------------ targets
    def _reward_weights(self, stream, hyper, update):
        """``(w_individual, w_team)`` of a reward stream at this update. The single critic of
        IR/TR/RS/Transfer (stream ``"reward"``) reads the traced one-hot ``hyper.reward``
        (:class:`irat_jax.config.RewardChoice`); Transfer switches at update
        ``hyper.transfer_update`` (``TrainConfig.transfer_update``)."""
        one, zero = jnp.float32(1.0), jnp.float32(0.0)
        if stream == "individual":
            return one, zero
        if stream == "team":
            return zero, one
        if stream != "reward":
            raise ValueError(f"unknown reward stream {stream!r}")
        r = hyper.reward
        transferred = (update >= hyper.transfer_update).astype(jnp.float32)
        w_i = r.individual + r.shaped + r.transfer * (1.0 - transferred)
        w_t = r.team + r.shaped * hyper.rs_weight + r.transfer * transferred
        return w_i, w_t

    def _targets(self, rs: RunnerState, traj: Transition, hyper):
        """Per critic: normalised values and targets, standardised advantages ``[T, E, N]``;
        value normalisers updated, PopArt heads rescaled."""
        c = self.config
        last_state = self._global_state(rs.obs, rs.env_state)
        _, last_values, last_raw = self._values(
            rs.params, rs.critic_h, rs.obs, last_state, rs.start, rs.value_norms
        )
        over = traj.terminated | traj.truncated
        terminal = traj.terminated if c.bootstrap_truncation else over
        per_agent = lambda x: x[..., None]
        out, norms, critics, weights = [], [], list(rs.params.critics), {}
        for i, (stream, local) in enumerate(zip(self.streams, self.critic_local, strict=True)):
            stats = rs.value_norms[i]
            raw = adv_lib.denormalize(stats, traj.values[i], c.value_norm)  # [T, rows]
            next_raw = jnp.concatenate([raw[1:], last_raw[i][None]], axis=0)
            if c.bootstrap_truncation:
                final_raw = adv_lib.denormalize(stats, traj.final_values[i], c.value_norm)
                trunc_rows = self._critic_start(traj.truncated, local)
                next_raw = jnp.where(trunc_rows, final_raw, next_raw)
            w_i, w_t = self._reward_weights(stream, hyper, rs.update)
            weights[f"critic{i}/w_individual"], weights[f"critic{i}/w_team"] = w_i, w_t
            reward = w_i * traj.reward_individual + w_t * per_agent(traj.reward_team)
            advantage, returns = adv_lib.gae(
                reward, self._per_agent(raw, local), self._per_agent(next_raw, local),
                per_agent(terminal), per_agent(over), c.gamma, c.gae_lambda,
            )
            if self.reference_popart:
                # the moments move per minibatch (see _update): the raw returns go into the
                # batch, and V_old is the head's output at rollout time, as stored there
                out.append({"value_old": self._per_agent(traj.values[i], local),
                            "target": returns, "adv": adv_lib.standardise(advantage, 1.0)})
                norms.append(stats)
                continue
            new_stats = stats
            if c.value_norm != "none":
                new_stats = stats.update(returns, 1.0, c.popart_beta)
            if c.value_norm == "popart":
                head = critics[i]["params"]["head"]
                critics[i] = {"params": {**critics[i]["params"],
                                         "head": adv_lib.popart_rescale(head, stats, new_stats)}}
            value_old = adv_lib.normalize(new_stats, self._per_agent(raw, local), c.value_norm)
            out.append({
                "value_old": value_old,
                "target": adv_lib.normalize(new_stats, returns, c.value_norm),
                "adv": adv_lib.standardise(advantage, 1.0),
            })
            norms.append(new_stats)
        params = rs.params.replace(critics=tuple(critics))
        return rs.replace(params=params, value_norms=tuple(norms)), out, weights

    # ------------------------------------------------------------------ batches
    def _sequences(self, x, pad_value=0):
        """``[T, E, ...]`` -> ``[L, S, ...]``: the rollout env after env (``E * T`` steps), cut
        into ``S`` chunks of ``L`` steps, the last one padded with ``pad_value`` if needed.

        This is the reference's recurrent batch layout: a chunk may run from the end of one
        env's rollout into the start of the next; the GRU restarts there from the next env's
        stored state (``reset``), so no step is wasted on padding and every step sees the
        hidden state it would see in a chunk of its own env."""
        c = self.config
        L, S = c.chunk, c.n_sequences
        x = jnp.swapaxes(x, 0, 1)
        x = x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])
        pad = S * L - x.shape[0]
        if pad:
            x = jnp.concatenate([x, jnp.full((pad,) + x.shape[1:], pad_value, x.dtype)], axis=0)
        return jnp.swapaxes(x.reshape((S, L) + x.shape[1:]), 0, 1)

    def _batch(self, traj: Transition, targets):
        """The rollout as training sequences: every leaf ``[L, S, ...]`` (``per_actor``'s
        ``[K, L, S, ...]``).

        ``reset`` marks the steps where every GRU restarts from a stored state instead of
        carrying its own: episode starts (state zero), the first step of each env's rollout
        and of each chunk (the state the rollout had there). ``per_actor["h"] [K, L, S, N, H]``
        and ``critic_h`` (per critic ``[L, S, H]``, or ``[L, S, N, H]`` for local input) hold
        those states; they are data, as the reference's stored ``rnn_states``.

        The leaves under ``per_actor`` (old log-probs, distributions, states) put the actor
        first, so their sequence axis is 2 (:func:`along_sequences`): the loss reads them
        actor first, and laying them out so once per update keeps the transposes out of the
        epochs. ``reset_rows [L, S, N]`` is ``reset`` per agent row, for the same reason."""
        c = self.config
        T, E, N, K = c.rollout_len, c.n_envs, self.n_agents, self.K
        rows = lambda x: x.reshape(x.shape[:1] + (E, N) + x.shape[2:])  # [T, E*N, ...]
        actor_last = lambda x: rows(jnp.moveaxis(x, 1, 2))  # [T, K, E*N, ...] -> [T, E, N, K, ...]
        zero_at = lambda start, h: jnp.where(start[..., None], 0.0, h)
        k_first = lambda x: jnp.moveaxis(x, 3, 0)  # [L, S, N, K, ...] -> [K, L, S, N, ...]
        start_rows = jnp.repeat(traj.start, N, axis=1)  # [T, E*N]
        actor_h = zero_at(start_rows[:, None], traj.actor_h)  # [T, K, E*N, H]
        critic_h = [
            self._sequences(zero_at(self._critic_start(traj.start, lc), h).reshape(
                (T, E, N, c.hidden) if lc else (T, E, c.hidden)))
            for h, lc in zip(traj.critic_h, self.critic_local, strict=True)
        ]
        first = jnp.zeros((T, E), bool).at[0].set(True)
        reset = self._sequences(traj.start | first, True).at[0].set(True)
        seq = {
            "obs": self._sequences(traj.obs),
            "global_state": (None if self.state_from_obs
                             else self._sequences(traj.global_state)),
            "mask": self._sequences(traj.mask, True) if self.masked else None,
            "reset": reset,
            "valid": self._sequences(jnp.ones((T, E), jnp.float32)),
            "action": self._sequences(rows(traj.action)),
            "reset_rows": jnp.repeat(reset, N, axis=1).reshape(reset.shape + (N,)),
            "targets": [{k: self._sequences(v) for k, v in t.items()} for t in targets],
            "critic_h": critic_h,
            # per actor, actor first: the layout the loss reads, made once per update
            "per_actor": {
                "logp": k_first(self._sequences(actor_last(traj.logp))),  # [K, L, S, N]
                "dist": jax.tree.map(lambda x: k_first(self._sequences(actor_last(x))),
                                     traj.dist),  # [K, L, S, N, A]
                "h": k_first(self._sequences(actor_last(actor_h))),  # [K, L, S, N, H]
            },
        }
        chex.assert_shape(seq["per_actor"]["h"], (K, c.chunk, c.n_sequences, N, c.hidden))
        return seq

    def _actor_dists(self, actor_params, mb):
        """Every actor over the minibatch's sequences: dist leaves ``[K, L, S, N, ...]``."""
        L, S, N = mb["valid"].shape[0], mb["valid"].shape[1], self.n_agents
        h_reset = mb["per_actor"]["h"].reshape(self.K, L, S * N, -1)
        _, dist = jax.vmap(self.actor.apply, in_axes=(0, 0, None, None, 0))(
            actor_params, jnp.zeros_like(h_reset[:, 0]), mb["obs"].reshape(L, S * N, -1),
            mb["reset_rows"].reshape(L, S * N), h_reset,
        )
        dist = self._masked(dist, mb["mask"])
        return jax.tree.map(lambda x: x.reshape((self.K, L, S, N) + x.shape[3:]), dist)

    def _critic_values(self, critic_params, mb):
        """Every critic over the minibatch's sequences: per critic ``[L, S, N]`` values."""
        c = self.config
        L, S, N = mb["valid"].shape[0], mb["valid"].shape[1], self.n_agents
        reset_rows = mb["reset_rows"].reshape(L, S * N)
        global_state = (self.env.global_state(mb["obs"]) if self.state_from_obs
                        else mb["global_state"])  # [L, S, state_dim]
        inputs = [
            (jnp.zeros((S * N if local else S, c.hidden)),
             mb["obs"].reshape(L, S * N, -1) if local else global_state,
             reset_rows if local else mb["reset"],
             mb["critic_h"][i].reshape(L, -1, c.hidden))
            for i, local in enumerate(self.critic_local)
        ]
        _, values = self._apply_critics(critic_params, inputs)
        return [jnp.broadcast_to(v.reshape(L, S, N) if local else v[..., None], (L, S, N))
                for v, local in zip(values, self.critic_local, strict=True)]

    # ------------------------------------------------------------------ losses
    def _loss(self, params: Params, mb, coef, hyper):
        """Every objective term on one minibatch. Returns ``(losses, metrics)`` where ``losses``
        is a dict of scalar losses to minimise (see ``_grads`` for how they combine)."""
        c, m = self.config, self.method
        L, S, N = mb["valid"].shape[0], mb["valid"].shape[1], self.n_agents
        valid = jnp.broadcast_to(mb["valid"][..., None], (L, S, N))
        mean = lambda x: losses.masked_mean(x, valid)
        dist = self._actor_dists(params.actors, mb)
        action = mb["action"]
        logp = jax.vmap(nets.log_prob, in_axes=(0, None, None))(dist, action, self.discrete)
        ent = jax.vmap(nets.entropy, in_axes=(0, None))(dist, self.discrete)
        logp_old = mb["per_actor"]["logp"]  # [K, L, S, N]
        dist_old = mb["per_actor"]["dist"]  # [K, L, S, N, A]
        adv = [t["adv"] for t in mb["targets"]]  # per critic, in the order of self.streams
        zero = jnp.float32(0.0)
        metrics = {}

        ratio = jnp.exp(logp[PI_I] - logp_old[PI_I])
        metrics["pi_I/ppo_clip_frac"] = mean(
            losses.clip_fraction(ratio, 1 - hyper.clip_eps, 1 + hyper.clip_eps))
        metrics["pi_I/entropy"] = mean(ent[PI_I])
        out = {}
        if m.objective == "irat":
            policy = lambda d, k: jax.tree.map(lambda x: x[k], d)
            kl_i = nets.kl(policy(dist_old, PI_T), policy(dist, PI_I), self.discrete,
                           c.kl_reduction)  # KL(pi_T,old || pi_I)
            out["pi_I"], m_i = losses.individual_policy_loss(
                logp[PI_I], logp_old[PI_I], logp_old[PI_T], adv[0], kl_i, ent[PI_I], valid,
                eps=hyper.clip_eps, xi=coef.xi, alpha=coef.alpha, ent_coef=coef.ent,
                use_icp=hyper.icp > 0.5, use_kl=hyper.ikl, sigma_clip=c.sigma_clip,
                floor=c.log_prob_floor)
            kl_t = nets.kl(policy(dist_old, PI_I), policy(dist, PI_T), self.discrete,
                           c.kl_reduction)  # KL(pi_I,old || pi_T)
            out["pi_T"], m_t = losses.team_policy_loss(
                logp[PI_T], logp_old[PI_I], adv[1], kl_t, ent[PI_T], valid, zeta=coef.zeta,
                beta=coef.beta, ent_coef=coef.ent, use_tcp=hyper.tcp > 0.5, use_kl=hyper.tkl,
                floor=c.log_prob_floor)
            metrics.update({f"pi_I/{k}": v for k, v in m_i.items()})
            metrics.update({f"pi_T/{k}": v for k, v in m_t.items()})
        else:
            if m.reward == "multi" and m.objective == "ppo":
                a = [hyper.mc_weight_individual * adv[0] + hyper.mc_weight_team * adv[1]]
            else:
                a = adv
            parts, m_i = losses.ppo_policy_loss(ratio, a, ent[PI_I], valid, eps=hyper.clip_eps,
                                                ent_coef=coef.ent)
            out.update({f"pi_I/{k}": v for k, v in parts.items()})
            metrics.update({f"pi_I/{k}": v for k, v in m_i.items()})
            for name in ("pi_I/sigma", "pi_I/sigma_clip_frac", "pi_I/icp_active_frac",
                         "pi_I/kl", "pi_I/kl_term", "pi_T/surrogate", "pi_T/rho",
                         "pi_T/clip_frac", "pi_T/tcp_active_frac", "pi_T/kl", "pi_T/kl_term",
                         "pi_T/entropy"):
                metrics[name] = zero

        critic_values = self._critic_values(params.critics, mb)
        for i, stream in enumerate(self.streams):
            t = mb["targets"][i]
            v = critic_values[i]
            vl = mean(losses.clipped_value_loss(v, t["value_old"], t["target"], hyper.value_clip,
                                                c.huber_delta))
            out[f"value/{stream}"] = vl
            metrics[f"value/{stream}"] = vl
        return out, metrics

    def _grads(self, params, mb, coef, hyper):
        """Gradients of every network. Actors and critics have disjoint parameters, so the
        sum of all losses gives each its own gradient; PCGrad instead combines the two
        objectives' actor gradients by surgery."""
        if self.method.objective != "pcgrad":
            def total(p):
                out, metrics = self._loss(p, mb, coef, hyper)
                return sum(out.values()), metrics

            grads, metrics = jax.grad(total, has_aux=True)(params)
            metrics["pcgrad/conflict"] = jnp.float32(0.0)
            return grads, metrics

        def parts(p):
            out, metrics = self._loss(p, mb, coef, hyper)
            rest = sum(v for k, v in out.items() if not k.startswith("pi_I/objective"))
            return jnp.stack([out["pi_I/objective0"], out["pi_I/objective1"], rest]), metrics

        jac, metrics = jax.jacrev(parts, has_aux=True)(params)
        g = [jax.tree.map(lambda x, i=i: x[i], jac) for i in range(3)]
        actors, conflict = pcgrad_sum(g[0].actors, g[1].actors)
        actors = jax.tree.map(jnp.add, actors, g[2].actors)
        metrics["pcgrad/conflict"] = conflict.astype(jnp.float32)
        return Params(actors=actors, critics=g[2].critics), metrics

    def _clip_grads(self, grads: Params):
        """Global-norm clipping per network (each actor, each critic), as the reference's
        four separately clipped optimisers."""
        max_norm = self.config.max_grad_norm

        def clip(tree, axis_sum):
            sq = sum(jnp.sum(x**2, axis=axis_sum(x)) for x in jax.tree.leaves(tree))
            norm = jnp.sqrt(sq)
            scale = jnp.minimum(1.0, max_norm / jnp.maximum(norm, 1e-12))
            return jax.tree.map(
                lambda x: x * jnp.reshape(scale, scale.shape + (1,) * (x.ndim - scale.ndim)), tree
            ), norm

        actors, actor_norm = clip(grads.actors, lambda x: tuple(range(1, x.ndim)))
        critics, critic_norms = zip(*(clip(g, lambda x: None) for g in grads.critics),
                                    strict=True)
        return Params(actors=actors, critics=tuple(critics)), actor_norm, critic_norms

    # ------------------------------------------------------------------ update
    def _update(self, rs: RunnerState, hyper: Hyper):
        c = self.config
        coef = coefficients(hyper, rs.update)
        rs, traj, rollout_stats = self._rollout(rs)
        rs, targets, weights = self._targets(rs, traj, hyper)
        seq = self._batch(traj, targets)
        n_seq = c.n_sequences
        mb_size = n_seq // c.n_minibatches

        def epoch(carry, key):
            if c.n_minibatches > 1:  # one minibatch is the whole batch: order is irrelevant
                perm = jax.random.permutation(key, n_seq)
                seq_p = along_sequences(lambda x, axis: jnp.take(x, perm, axis=axis), seq)
            else:
                seq_p = seq

            def minibatch(carry, i):
                params, opt_state, norms = carry
                mb = along_sequences(lambda x, axis: jax.lax.dynamic_slice_in_dim(
                    x, i * mb_size, mb_size, axis), seq_p)
                if self.reference_popart:
                    mb, heads, norms = self._reference_popart(params, mb, norms)
                grads, metrics = self._grads(params, mb, coef, hyper)
                if self.reference_popart:
                    # the head is neither among the optimiser's parameters nor in the clip
                    # norm: the live head their clip sees was made by PopArt.update after
                    # the forward pass, so it has no gradient
                    grads = grads.replace(critics=tuple(_with_head(g, jax.tree.map(
                        jnp.zeros_like, g["params"]["head"])) for g in grads.critics))
                grads, actor_norm, critic_norms = self._clip_grads(grads)
                updates, opt_state = self.optimizer.update(grads, opt_state, params)
                params = jax.tree.map(lambda p, u: p - hyper.lr * u, params, updates)
                if self.reference_popart:
                    params = params.replace(critics=tuple(
                        _with_head(p, h) for p, h in zip(params.critics, heads, strict=True)))
                metrics["grad_norm/pi_I"] = actor_norm[PI_I]
                metrics["grad_norm/pi_T"] = (actor_norm[PI_T] if self.K == 2
                                             else jnp.float32(0.0))
                return (params, opt_state, norms), metrics

            return jax.lax.scan(minibatch, carry, jnp.arange(c.n_minibatches))

        key, k_epochs = jax.random.split(rs.key)
        (params, opt_state, norms), metrics = jax.lax.scan(
            epoch, (rs.params, rs.opt_state, rs.value_norms), jax.random.split(k_epochs, c.epochs)
        )
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics.update(rollout_stats)
        metrics.update(weights)
        metrics.update({f"coef/{k}": v for k, v in vars(coef).items()})
        rs = rs.replace(params=params, opt_state=opt_state, value_norms=norms,
                        update=rs.update + 1, key=key)
        return rs, metrics

    def _reference_popart(self, params, mb, norms):
        """The authors' PopArt step inside one value-loss call, per critic: the moments move
        with the minibatch's raw returns, the loss's target is normalised with the new
        moments, and the (frozen) head is rescaled, to be put in place after the step (the
        values of this step were computed with the old head). Returns ``(mb, heads, norms)``."""
        c = self.config
        valid = mb["valid"][..., None]
        targets, heads, new_norms = [], [], []
        for i, t in enumerate(mb["targets"]):
            head, stats = adv_lib.reference_popart_update(
                params.critics[i]["params"]["head"], norms[i], t["target"], valid,
                c.popart_beta)
            targets.append({**t, "target": adv_lib.normalize(stats, t["target"], c.value_norm)})
            heads.append(head)
            new_norms.append(stats)
        return {**mb, "targets": targets}, heads, tuple(new_norms)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, rs: RunnerState, key):
        """Deterministic episodes of every actor in fresh environments, as the authors' evaluation:
        ``eval_envs`` envs, ``eval_steps`` steps, GRU from zero, common random numbers for
        all actors. Returns team return per episode and mean individual reward per step."""
        c = self.config
        E, N = c.eval_envs, self.n_agents
        k_reset, k_steps = jax.random.split(key)
        obs0, st0 = jax.vmap(self.env.reset, in_axes=(0, None))(
            jax.random.split(k_reset, E), self.env_params
        )

        def run(actor_params):
            def step(carry, key):
                obs, st, h, start = carry
                h, dist = self.actor.apply(
                    actor_params, h, obs.reshape(1, E * N, -1), jnp.repeat(start, N)[None]
                )
                dist = self._masked(dist, self._mask(st))
                a = nets.mode(jax.tree.map(lambda x: x[0], dist), self.discrete)
                obs, st, rew, done, info = jax.vmap(self.env.step, in_axes=(0, 0, 0, None))(
                    jax.random.split(key, E), st, a.reshape((E, N) + a.shape[1:]),
                    self.env_params,
                )
                counts = tuple(info[k] for k in self.eval_counts)
                return (obs, st, h, done.episode_over), (rew.team, rew.individual.mean(-1),
                                                         counts)

            init = (obs0, st0, jnp.zeros((E * N, c.hidden)), jnp.ones((E,), bool))
            _, (team, ind, counts) = jax.lax.scan(step, init,
                                                  jax.random.split(k_steps, c.eval_steps))
            per_game = tuple(jnp.mean(jnp.sum(x, axis=0)) for x in counts)
            return jnp.mean(jnp.sum(team, axis=0)), jnp.mean(ind), per_game

        team, ind, counts = jax.vmap(run)(rs.params.actors)
        t, i = self.team_actor, PI_I
        # The env's own per-episode counts (football: goals, shots, passes, tackles).
        extra = {}
        for k, x in zip(self.eval_counts, counts, strict=True):
            extra[f"eval/{k}"], extra[f"eval/{k}_individual_policy"] = x[t], x[i]
        return {
            **extra,
            "eval/team_return": team[t],  # the team policy (the only policy if one actor)
            "eval/team_return_individual_policy": team[i],
            "eval/individual_reward": ind[t],
            "eval/individual_reward_individual_policy": ind[i],
            "eval/exp_individual_reward": jnp.exp(ind[t]),
            "eval/exp_individual_reward_individual_policy": jnp.exp(ind[i]),
        }

    # ------------------------------------------------------------------ driving
    def _block(self, rs: RunnerState, hyper: Hyper):
        """``eval_every`` updates, then one evaluation."""
        rs, train_metrics = jax.lax.scan(
            lambda s, _: self._update(s, hyper), rs, None, length=self.config.eval_every
        )
        key, k_eval = jax.random.split(rs.key)
        rs = rs.replace(key=key)
        return rs, (train_metrics, self.evaluate(rs, k_eval))

    def run(self, rs: RunnerState, hyper: Hyper, n_blocks: int):
        """Continue training for ``n_blocks`` evaluation intervals. Metrics: train
        ``[n_blocks, eval_every]``, eval ``[n_blocks]``."""
        return jax.lax.scan(lambda s, _: self._block(s, hyper), rs, None, length=n_blocks)

    def initial_eval(self, rs: RunnerState):
        key, k_eval = jax.random.split(rs.key)
        return rs.replace(key=key), self.evaluate(rs, k_eval)

    def train(self, key, hyper: Hyper | None = None):
        """The whole run. Returns ``(state, metrics)``; ``metrics["train"]`` leaves are
        ``[n_updates]`` and ``metrics["eval"]`` leaves ``[n_evals + 1]`` (the first before
        any update)."""
        hyper = self.config.hyper() if hyper is None else hyper
        rs = self.init(key)
        rs, eval0 = self.initial_eval(rs)
        rs, (train_m, eval_m) = self.run(rs, hyper, self.config.n_evals)
        train_m = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), train_m)
        eval_m = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), eval0, eval_m)
        return rs, {"train": train_m, "eval": eval_m}


def along_sequences(f, seq):
    """``f(leaf, axis)`` on every leaf of a training batch, ``axis`` = its sequence axis: 1,
    or 2 under ``per_actor`` (actor first)."""
    per_actor = jax.tree.map(lambda x: f(x, 2), seq["per_actor"])
    rest = jax.tree.map(lambda x: f(x, 1), {k: v for k, v in seq.items() if k != "per_actor"})
    return {**rest, "per_actor": per_actor}


def make_train(config: TrainConfig, env=None, env_params=None) -> Trainer:
    """Build the trainer for ``config``; ``trainer.train(key[, hyper])`` is the whole run
    (``hyper``: :meth:`TrainConfig.hyper`'s values unless given).

    ``env`` (an :class:`envs.MultiAgentEnv`, with ``env_params`` or its defaults) replaces the
    registered scenario ``config.scenario``, e.g. a test-only or user-defined environment."""
    return Trainer(config, env, env_params)


def _with_head(critic_params: dict, head: dict) -> dict:
    return {"params": {**critic_params["params"], "head": head}}

