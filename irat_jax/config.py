"""Configuration: one frozen dataclass, the method registry and the paper's per-scenario presets.

:class:`TrainConfig` holds everything. Its fields split in two:

* static fields (sizes, counts, which loss terms are on, schedule lengths) fix the compiled
  program and are hashable;
* sweepable scalars (learning rate, clip ranges, schedule endpoints, KL coefficients, reward
  weights) are gathered by :meth:`TrainConfig.hyper` into a :class:`Hyper` pytree that the
  trainer takes as a traced argument, so a notebook can ``vmap`` over a grid of them.

Each method (IRAT, the baselines and the ablations) is a :class:`Method`: a set of switches
over the one trainer, never a copy of it. ``METHODS`` maps names to them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

from flax import struct

# --------------------------------------------------------------------------------------
# Methods
# --------------------------------------------------------------------------------------

OBJECTIVES = ("irat", "ppo", "pcgrad")
REWARDS = ("individual", "team", "shaped", "transfer", "multi")


@dataclass(frozen=True)
class Method:
    """Which loss terms, rewards and critics a method uses.

    objective:
        ``"irat"``: two actors, pi_I (behaviour, eq. 5) and pi_T (team, eq. 7), each with its
        own critic; ``"ppo"``: one actor, one PPO-clip objective on ``reward``'s advantage;
        ``"pcgrad"``: one actor, one PPO-clip objective per critic, gradients combined by
        gradient surgery (Yu et al. 2020).
    reward:
        for single-actor methods, what the advantage is built from: ``"individual"`` (IR),
        ``"team"`` (TR), ``"shaped"`` r_i + w r_hat (RS), ``"transfer"`` individual then team
        (Transfer), ``"multi"`` two critics, standardised A_I + A_T (Multi-Critic, PCGrad).
    icp, tcp, ikl, tkl:
        IRAT's four parts: the cooperation-oriented clip of pi_I (eq. 2-4), the PPO clip of
        pi_T (eq. 7), the KL regulariser of pi_I (eq. 5) and of pi_T (eq. 7).
    """

    objective: str
    reward: str = "individual"
    icp: bool = True
    tcp: bool = True
    ikl: bool = True
    tkl: bool = True
    description: str = ""

    @property
    def n_actors(self) -> int:
        return 2 if self.objective == "irat" else 1

    @property
    def critics(self) -> tuple[str, ...]:
        """Reward stream of each critic, in order."""
        if self.objective == "irat" or self.reward == "multi":
            return ("individual", "team")
        return ("reward",)  # one critic, its reward chosen by ``reward`` (traced, see Hyper)


def _irat(icp, tcp, ikl, tkl, description):
    return Method("irat", "multi", icp=icp, tcp=tcp, ikl=ikl, tkl=tkl, description=description)


METHODS: dict[str, Method] = {
    "irat": _irat(True, True, True, True, "IRAT: both clips (ICP, TCP) and both KL terms"),
    "ir": Method("ppo", "individual", description="MAPPO on the individual rewards only"),
    "tr": Method("ppo", "team", description="MAPPO on the team reward only"),
    "rs": Method("ppo", "shaped", description="MAPPO on r_i + w * r_hat (reward shaping)"),
    "transfer": Method(
        "ppo", "transfer", description="MAPPO on r_i until the switch update, then on r_hat"
    ),
    "multi_critic": Method(
        "ppo", "multi", description="one actor, two critics, A = w_I A_I + w_T A_T"
    ),
    "pcgrad": Method(
        "pcgrad",
        "multi",
        description="one actor, two PPO objectives, conflicting gradients projected",
    ),
    # Ablations of paper section 5.5 (reference section 3.7).
    "kl": _irat(False, False, True, True, "ablation: both KL terms, no clips"),
    "klicp": _irat(True, False, True, True, "ablation: both KL terms and ICP"),
    "kltcp": _irat(False, True, True, True, "ablation: both KL terms and TCP"),
    "cp": _irat(True, True, False, False, "ablation: both clips, no KL"),
    "iklcp": _irat(True, True, True, False, "ablation: both clips and the individual KL"),
    "tklcp": _irat(True, True, False, True, "ablation: both clips and the team KL"),
}
BASELINES = ("irat", "ir", "tr", "rs", "transfer", "multi_critic", "pcgrad")
ABLATIONS = ("kl", "klicp", "kltcp", "cp", "iklcp", "tklcp", "irat")
# Methods whose differences are all traced (Hyper switches), so they share one program.
FAMILIES = (("irat", "kl", "klicp", "kltcp", "cp", "iklcp", "tklcp"),
            ("ir", "tr", "rs", "transfer"))


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; valid methods: {', '.join(METHODS)}")
    return METHODS[name]


# --------------------------------------------------------------------------------------
# Sweepable scalars
# --------------------------------------------------------------------------------------


@struct.dataclass
class Hyper:
    """Scalars the compiled program takes as traced inputs (vmappable for sweeps)."""

    lr: float
    clip_eps: float  # PPO clip of the behaviour policy (epsilon)
    value_clip: float
    zeta_start: float  # team-policy clip (eq. 7)
    zeta_end: float
    xi_start: float  # cooperation-oriented clip range (eq. 2)
    xi_end: float
    alpha_start: float  # KL coefficient of pi_I (eq. 5)
    alpha_end: float
    beta_start: float  # KL coefficient of pi_T (eq. 7)
    beta_end: float
    ent_start: float
    ent_end: float
    rs_weight: float  # RS: r_i + rs_weight * r_hat
    mc_weight_individual: float  # Multi-Critic advantage weights
    mc_weight_team: float
    # IRAT's four parts as 0/1 switches, set from the method. Traced, so the IRAT ablations
    # share one compiled program (and can be vmapped side by side).
    icp: float = 1.0
    tcp: float = 1.0
    ikl: float = 1.0
    tkl: float = 1.0
    # The single-critic methods' reward as an index into SINGLE_REWARDS, also traced, so IR,
    # TR, RS and Transfer share one compiled program.
    reward_kind: float = 0.0
    transfer_switch: float = 0.5  # fraction of the run after which Transfer uses r_hat


SWITCHES = ("icp", "tcp", "ikl", "tkl", "reward_kind", "transfer_switch")
SINGLE_REWARDS = ("individual", "team", "shaped", "transfer")
HYPER_FIELDS = tuple(f.name for f in fields(Hyper) if f.name not in SWITCHES)

# --------------------------------------------------------------------------------------
# The configuration
# --------------------------------------------------------------------------------------

ACTIVATIONS = ("tanh", "relu")
NETWORKS = ("gru", "groups")
LOG_STD = ("state", "learned")
VALUE_NORMS = ("popart", "running", "none")
KL_REDUCTIONS = ("sum", "mean")
SIGMA_CLIPS = ("symmetric", "zero_to_xi")


@dataclass(frozen=True)
class TrainConfig:
    """Everything one training run needs. Defaults: the paper's continuous Predator-Prey."""

    # --- problem ---
    scenario: str = "predator_prey"  # any name of envs.REGISTRY
    action: str = "continuous"  # "continuous" or "discrete"
    method: str = "irat"  # any name of METHODS
    env_overrides: tuple = ()  # ((param, value), ...) passed to envs.make
    # --- budget and layout (reference section 5) ---
    total_steps: int = 2_000_000  # env steps (one step of one env, all agents)
    n_envs: int = 8
    rollout_len: int = 25
    eval_every: int = 25  # updates between evaluations
    eval_envs: int = 8
    eval_steps: int = 25
    # --- base learner (Table B.1, reference 3.1) ---
    epochs: int = 10
    n_minibatches: int = 1
    chunk_len: int = 10  # recurrent chunk length; 0 = whole rollout (full BPTT)
    hidden: int = 64
    network: str = "gru"  # "groups": table B.5's per-group feed-forward net (football)
    activation: str = "tanh"  # the reference ran Tanh (the paper's table says ReLU)
    log_std: str = "state"  # "state": tanh(Linear(h)) as the reference; "learned": a vector
    value_norm: str = "popart"
    popart_beta: float = 0.99999
    gamma: float = 0.99
    gae_lambda: float = 0.95
    huber_delta: float = 10.0
    max_grad_norm: float = 10.0
    adam_eps: float = 1e-5
    bootstrap_truncation: bool = False  # the reference treats time-limit ends as terminal
    # --- IRAT details ---
    kl_reduction: str = "sum"  # Gaussian KL over action dims; the reference averages
    sigma_clip: str = "symmetric"  # eq. 2; "zero_to_xi": the reference's continuous-Attack run
    log_prob_floor: float = -50.0  # the reference clamps the other policy's log-prob
    same_init: bool = True  # pi_T starts as a copy of pi_I (reference policy_use_same_init)
    # --- schedule lengths, in updates (reference section 3.5) ---
    xi_updates: int = 10_000
    alpha_updates: int = 10_000
    beta_updates: int = 10_000
    zeta_updates: int = 10_000
    ent_updates: int = 8_000
    # Scale every schedule length by n_updates / schedule_reference_updates (for short runs).
    scale_schedules: bool = False
    schedule_reference_updates: int = 10_000
    transfer_switch: float = 0.5  # fraction of the run after which Transfer uses r_hat
    # --- sweepable scalars (see Hyper) ---
    lr: float = 3e-4
    clip_eps: float = 0.2
    value_clip: float = 0.2
    zeta_start: float = 0.2
    zeta_end: float = 0.2
    xi_start: float = 3.0
    xi_end: float = 0.5
    alpha_start: float = 0.0
    alpha_end: float = 1.0
    beta_start: float = 1.0
    beta_end: float = 0.0
    ent_start: float = 0.1
    ent_end: float = 0.01
    rs_weight: float = 1.0
    mc_weight_individual: float = 1.0
    mc_weight_team: float = 1.0

    def __post_init__(self):
        self.validate()

    # -- derived sizes (never written back) ---------------------------------------------
    @property
    def steps_per_update(self) -> int:
        return self.n_envs * self.rollout_len

    @property
    def n_evals(self) -> int:
        """Evaluations after update 0 (one more is made before training)."""
        return self.total_steps // (self.steps_per_update * self.eval_every)

    @property
    def n_updates(self) -> int:
        """Updates actually run: a whole number of evaluation intervals."""
        return self.n_evals * self.eval_every

    @property
    def chunk(self) -> int:
        return self.rollout_len if self.chunk_len <= 0 else min(self.chunk_len, self.rollout_len)

    @property
    def n_sequences(self) -> int:
        """Training sequences per rollout: its ``n_envs * rollout_len`` steps, env after env,
        cut into chunks of ``chunk`` steps (the last one padded if they do not divide)."""
        return -(-self.n_envs * self.rollout_len // self.chunk)

    @property
    def method_spec(self) -> Method:
        return get_method(self.method)

    def schedule_length(self, name: str) -> int:
        n = getattr(self, f"{name}_updates")
        if self.scale_schedules:
            n = n * self.n_updates / self.schedule_reference_updates
        return max(int(round(n)), 1)

    def hyper(self) -> Hyper:
        """The traced scalars of this config (with the method's four switches)."""
        m = self.method_spec
        switches = {name: float(getattr(m, name)) for name in SWITCHES[:4]}
        kind = SINGLE_REWARDS.index(m.reward) if m.reward in SINGLE_REWARDS else 0
        switches.update(reward_kind=float(kind), transfer_switch=float(self.transfer_switch))
        return Hyper(**{name: float(getattr(self, name)) for name in HYPER_FIELDS}, **switches)

    def program_key(self) -> TrainConfig:
        """Two configs compile to the same program exactly when their keys are equal: the
        method becomes its family's first member and the traced scalars are blanked."""
        family = next((f for f in FAMILIES if self.method in f), (self.method,))
        blank = {name: 0.0 for name in HYPER_FIELDS}
        return dataclasses.replace(self, method=family[0], transfer_switch=0.5, **blank)

    def replace(self, **changes) -> TrainConfig:
        check_fields(changes)
        return dataclasses.replace(self, **changes)

    # -- validation -----------------------------------------------------------------------
    def validate(self):
        import envs

        def choice(name, valid):
            value = getattr(self, name)
            if value not in valid:
                raise ValueError(
                    f"{name}={value!r} is not valid; choose one of: {', '.join(valid)}"
                )

        if self.scenario not in envs.REGISTRY:
            raise ValueError(
                f"unknown scenario {self.scenario!r}; valid scenarios: {', '.join(envs.names())}"
            )
        choice("action", envs.REGISTRY[self.scenario].supported_actions)
        get_method(self.method)
        choice("activation", ACTIVATIONS)
        choice("network", NETWORKS)
        if self.network == "groups" and envs.REGISTRY[self.scenario].obs_groups is None:
            raise ValueError(f"network='groups' needs an env with observation groups; "
                             f"{self.scenario!r} has none (valid: network='gru')")
        choice("log_std", LOG_STD)
        choice("value_norm", VALUE_NORMS)
        choice("kl_reduction", KL_REDUCTIONS)
        choice("sigma_clip", SIGMA_CLIPS)
        positive = ("n_envs", "rollout_len", "eval_every", "eval_envs", "eval_steps", "epochs",
                    "n_minibatches", "hidden", "total_steps")
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        nonneg = ("lr", "clip_eps", "value_clip", "zeta_start", "zeta_end", "xi_start", "xi_end",
                  "alpha_start", "alpha_end", "beta_start", "beta_end", "ent_start", "ent_end")
        for name in nonneg:
            if float(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.gamma <= 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"gamma and gae_lambda must lie in [0, 1], got {self.gamma}, "
                             f"{self.gae_lambda}")
        if not 0.0 <= self.transfer_switch <= 1.0:
            raise ValueError(f"transfer_switch must lie in [0, 1], got {self.transfer_switch}")
        if self.n_evals < 1:
            raise ValueError(
                f"total_steps={self.total_steps} is shorter than one evaluation interval "
                f"(eval_every={self.eval_every} updates x {self.steps_per_update} steps = "
                f"{self.eval_every * self.steps_per_update} steps)"
            )
        if self.n_sequences % self.n_minibatches:
            raise ValueError(
                f"n_minibatches={self.n_minibatches} must divide the {self.n_sequences} "
                f"training sequences of a rollout ({self.n_envs} envs x {self.rollout_len} "
                f"steps in chunks of {self.chunk})"
            )


CONFIG_FIELDS = tuple(f.name for f in fields(TrainConfig))


def check_fields(changes: dict):
    bad = sorted(set(changes) - set(CONFIG_FIELDS))
    if bad:
        raise ValueError(
            f"unknown config field(s) {', '.join(map(repr, bad))}; valid fields: "
            f"{', '.join(CONFIG_FIELDS)}"
        )


# --------------------------------------------------------------------------------------
# Per-scenario presets (paper Table B.2, reference section 5)
# --------------------------------------------------------------------------------------

_PP = dict(lr=3e-4, ent_start=0.1, ent_end=0.01, ent_updates=8000, xi_start=3.0, xi_end=0.5,
           xi_updates=10000, alpha_start=0.0, alpha_end=1.0, alpha_updates=10000,
           beta_start=1.0, beta_end=0.0, beta_updates=10000)
PRESETS: dict[tuple[str, str], dict] = {
    ("predator_prey", "continuous"): _PP,
    ("predator_prey_positive", "continuous"): _PP,
    ("spread", "continuous"): dict(
        lr=7e-4, ent_start=0.2, ent_end=0.05, ent_updates=9000, xi_start=3.0, xi_end=0.5,
        xi_updates=10000, alpha_start=0.2, alpha_end=2.0, alpha_updates=10000,
        beta_start=1.5, beta_end=0.0, beta_updates=8000),
    ("attack", "continuous"): dict(_PP),
    ("predator_prey", "discrete"): dict(
        lr=7e-4, ent_start=0.1, ent_end=0.01, ent_updates=8000, xi_start=5.0, xi_end=3.0,
        xi_updates=10000, alpha_start=0.0, alpha_end=1.5, alpha_updates=10000,
        beta_start=0.8, beta_end=0.0, beta_updates=10000),
    ("spread", "discrete"): dict(
        lr=7e-4, ent_start=0.15, ent_end=0.01, ent_updates=9000, xi_start=3.0, xi_end=0.5,
        xi_updates=10000, alpha_start=0.2, alpha_end=2.0, alpha_updates=10000,
        beta_start=1.5, beta_end=0.0, beta_updates=6000),
    ("attack", "discrete"): dict(
        lr=7e-4, ent_start=0.3, ent_end=0.1, ent_updates=8000, xi_start=3.0, xi_end=0.5,
        xi_updates=10000, alpha_start=0.0, alpha_end=1.0, alpha_updates=10000,
        beta_start=1.0, beta_end=0.0, beta_updates=10000),
}
# Multiwalker (reference section 2, multiwalker_irat.sh): 500-step rollouts, 6M steps = 1500
# updates; xi *rises* 0.2 -> 0.5; alpha (pi_I's KL) 0 -> 1, beta (pi_T's KL) 1.5 -> 0.5;
# Transfer switches at update 750 (half the run). Evaluation plays the 500-step limit.
PRESETS[("multiwalker", "continuous")] = dict(
    total_steps=6_000_000, rollout_len=500, eval_steps=500, eval_every=10,
    lr=5e-4, ent_start=0.1, ent_end=0.01, ent_updates=1200, xi_start=0.2, xi_end=0.5,
    xi_updates=1500, alpha_start=0.0, alpha_end=1.0, alpha_updates=1500,
    beta_start=1.5, beta_end=0.5, beta_updates=1500, zeta_updates=1500,
    schedule_reference_updates=1500)
# SMAC (appendix C.3, the authors' smac_<map>_irat.sh and the baselines' smac_<map>.sh):
# 8 rollout threads x 400 steps = 3,200 steps per update; the schedules' "episodes" are
# updates and span the whole run (1000 updates = 3.2M steps, 1250 = 4.0M). The fork's
# defaults apply otherwise: ReLU, lr 5e-4, entropy 0.01 (constant), ValueNorm (no PopArt),
# chunks of 10. Transfer switches at 500 of 1000 updates (change_reward_episode).
# Evaluation plays one episode limit. Not reproduced: the 3s_vs_5z script turns the GRU off
# (its --use_recurrent_policy is a store_false flag) and stacks 4 frames; here the GRU stays.
_SMAC = dict(n_envs=8, rollout_len=400, n_minibatches=1, chunk_len=10, activation="relu",
             value_norm="running", lr=5e-4, ent_start=0.01, ent_end=0.01, eval_every=5,
             eval_envs=8, transfer_switch=0.5)
PRESETS[("smax_3s_vs_5z", "discrete")] = dict(
    _SMAC, total_steps=3_200_000, epochs=15, clip_eps=0.05, eval_steps=250,
    xi_start=1.0, xi_end=0.05, zeta_start=0.05, zeta_end=0.05, alpha_start=0.0,
    alpha_end=0.5, beta_start=9.0, beta_end=1.0, schedule_reference_updates=1000,
    **{f"{k}_updates": 1000 for k in ("xi", "zeta", "alpha", "beta", "ent")})
PRESETS[("smax_10m_vs_11m", "discrete")] = dict(
    _SMAC, total_steps=4_000_000, epochs=10, clip_eps=0.2, eval_steps=150,
    xi_start=0.5, xi_end=0.2, zeta_start=0.2, zeta_end=0.2, alpha_start=0.0,
    alpha_end=0.1, beta_start=30.0, beta_end=2.0, schedule_reference_updates=1250,
    **{f"{k}_updates": 1250 for k in ("xi", "zeta", "alpha", "beta", "ent")})
# Football (section 5.6, appendix B.2, table B.5): updates of 1,024 steps (8 envs x 128), 8
# epochs over minibatches of 256 steps (4 of them), lambda 0.97, gamma 0.993, lr 1.9896e-4,
# entropy 0.001, gradient clip 40, the per-group feed-forward network with ReLU; the reward
# scale 5 is the env's ``reward_scale``. IRAT: xi 0.5 -> 0.2, alpha 0 -> 0.005, beta
# 0.005 -> 0, each over 10M steps (9,766 updates). 50M steps; evaluation every ~500k steps
# (488 updates) over 50 games of 3,000 steps. Transfer switches after 20M of the 50M steps.
# Not expressible: the value loss coefficient 0.25 (each critic has its own Adam state here,
# so a constant factor on its loss is divided out, up to Adam's epsilon and the clip norm).
PRESETS[("football", "discrete")] = dict(
    total_steps=50_000_000, n_envs=8, rollout_len=128, chunk_len=16, n_minibatches=4,
    epochs=8, network="groups", activation="relu", gamma=0.993, gae_lambda=0.97,
    lr=1.9896e-4, clip_eps=0.2, max_grad_norm=40.0, ent_start=0.001, ent_end=0.001,
    xi_start=0.5, xi_end=0.2, alpha_start=0.0, alpha_end=0.005, beta_start=0.005,
    beta_end=0.0, zeta_start=0.2, zeta_end=0.2, eval_every=488, eval_envs=50,
    eval_steps=3000, transfer_switch=0.4, schedule_reference_updates=48_828,
    **{f"{k}_updates": 9_766 for k in ("xi", "alpha", "beta", "zeta", "ent")})
# No discrete positive-reward script exists; it uses the discrete Predator-Prey values.
PRESETS[("predator_prey_positive", "discrete")] = PRESETS[("predator_prey", "discrete")]

# What the reference code did where it departs from the paper's equations (issue text):
# the continuous-Attack run clipped sigma to [0, xi], and the Gaussian KL is averaged.
REFERENCE_VARIANT: dict[tuple[str, str], dict] = {
    key: dict(kl_reduction="mean", **({"sigma_clip": "zero_to_xi"}
                                      if key == ("attack", "continuous") else {}))
    for key in PRESETS
}
VARIANTS = ("paper", "reference")


def preset(scenario: str, action: str | None = None, method: str = "irat",
           variant: str = "paper", **overrides) -> TrainConfig:
    """The paper's configuration for a scenario, then ``overrides`` on top. ``action``:
    the scenario's default action type if None (continuous, or discrete for SMAX).

    ``variant="reference"`` also applies the reference code's departures from the paper's
    equations (see ``REFERENCE_VARIANT``).
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; valid variants: {', '.join(VARIANTS)}")
    check_fields(overrides)
    import envs

    if scenario in envs.REGISTRY and action is None:
        action = envs.default_action(scenario)
    values = dict(PRESETS.get((scenario, action), {}))
    if variant == "reference":
        values.update(REFERENCE_VARIANT.get((scenario, action), {}))
    values.update(overrides)
    return TrainConfig(scenario=scenario, action=action, method=method, **values)


__all__ = [
    "ABLATIONS",
    "BASELINES",
    "CONFIG_FIELDS",
    "METHODS",
    "PRESETS",
    "Hyper",
    "Method",
    "TrainConfig",
    "get_method",
    "preset",
]
