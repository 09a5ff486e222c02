"""The configuration's declarations: traced versus static fields, schedules as values, the
round trip through a run folder's config.json (old folders included) and the presets."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

import envs
from irat_jax import config as cfg
from irat_jax.config import PRESETS, Schedule, TrainConfig, preset


def test_every_scenario_action_pair_has_a_preset_and_nothing_else_does():
    pairs = {(n, a) for n, c in envs.REGISTRY.items() for a in c.supported_actions}
    assert pairs == set(PRESETS)
    with pytest.raises(ValueError, match="action='discrete' is not valid for 'multiwalker'"):
        preset("multiwalker", "discrete")


def test_traced_fields_leave_the_program_and_static_fields_fix_it():
    base = preset("spread", method="ir")
    same = [base.replace(lr=1e-2), base.replace(**{"xi.end": 0.1, "alpha.start": 3.0}),
            base.replace(rs_weight=0.3, transfer_switch=0.9),
            base.replace(total_steps=4 * base.total_steps),  # a block ignores the budget
            preset("spread", method="tr"), preset("spread", method="transfer")]
    for c in same:
        assert c.program_key() == base.program_key()
    other = [base.replace(epochs=3), base.replace(**{"xi.updates": 5}),
             preset("spread", method="irat"), preset("spread", method="multi_critic")]
    for c in other:
        assert c.program_key() != base.program_key()


def test_hyper_carries_every_traced_field_and_the_method():
    c = preset("spread", method="rs", rs_weight=0.25, **{"beta.end": 0.5})
    h = c.hyper()
    # Transfer's switch enters as the update it names, not as the fraction
    assert {f.name for f in dataclasses.fields(h)} == (
        set(cfg.TRACED_FIELDS) - {"transfer_switch"} | set(cfg.IRAT_PARTS)
        | {"reward", "transfer_update"})
    assert h.rs_weight == 0.25 and h.beta == Schedule(1.5, 0.5, 8000)
    assert h.reward == cfg.RewardChoice(shaped=1.0)
    assert preset("spread", method="klicp").hyper().tcp == 0.0
    # Transfer's switch update, rounded as the program used to round it: 0.7 is 0.69999999
    # in float32, times 5 rounds to the float32 3.5, and that rounds half to even to 4;
    # 0.5 * 5 = 2.5 rounds to 2
    t = preset("spread", method="transfer", transfer_switch=0.7, eval_every=1,
               total_steps=5 * c.steps_per_update)
    assert t.n_updates == 5 and t.hyper().transfer_update == 4.0
    assert t.replace(transfer_switch=0.5).hyper().transfer_update == 2.0
    # a schedule's ends are leaves, its length is not: a sweep stacks the ends only
    leaves = jax.tree.leaves(h.beta)
    assert leaves == [1.5, 0.5]
    stacked = jax.tree.map(lambda *x: np.asarray(x), h, h)
    assert stacked.beta.updates == 8000 and stacked.beta.end.shape == (2,)


def test_scaled_schedules_reach_hyper():
    c = preset("spread", total_steps=8 * 25 * 100, scale_schedules=True)
    assert c.n_updates == 100
    assert c.hyper().beta == Schedule(1.5, 0.0, 80)  # 8000 of 10000 updates -> 80 of 100


def test_config_round_trips_through_json_and_reads_old_folders():
    c = preset("attack", "discrete", "pcgrad", variant="reference",
               env_overrides=(("max_steps", 30),), **{"xi.end": 0.25})
    saved = json.loads(json.dumps(c.to_dict()))
    assert TrainConfig.from_dict(saved) == c
    # a folder written before schedules were values: flat start/end/updates names
    old = {k: v for k, v in saved.items() if k not in cfg.SCHEDULES}
    for name in cfg.SCHEDULES:
        for part in cfg.SCHEDULE_PARTS:
            old[f"{name}_{part}"] = saved[name][part]
    assert TrainConfig.from_dict(old) == c


@pytest.mark.parametrize("path, text, value", [
    ("lr", "1e-3", 1e-3), ("epochs", "4", 4), ("same_init", "false", False),
    ("xi.end", "0.3", 0.3), ("xi.updates", "500", 500),
    ("xi", "3,0.5,100", Schedule(3.0, 0.5, 100)), ("xi", "3,0.5,1e4", Schedule(3.0, 0.5, 10_000)),
    ("env_overrides", '[["max_steps", 5]]', (("max_steps", 5),)),
])
def test_set_values_are_parsed_as_the_declared_type(path, text, value):
    from experiments.cli import parse_value

    got = parse_value(path, text)
    assert got == value and type(got) is type(value)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown config field 'xi\.stop'.*xi\.end"):
        preset("spread", **{"xi.stop": 1.0})


def test_from_dict_takes_schedules_and_rejects_other_values():
    assert TrainConfig.from_dict({"xi": Schedule(1.0, 0.5, 7)}).xi == Schedule(1.0, 0.5, 7)
    with pytest.raises(ValueError, match="xi must be a Schedule"):
        TrainConfig.from_dict({"xi": [1.0, 0.5, 7]})


def test_a_long_budget_with_large_updates_is_accepted():
    """The eval-interval fit must not judge --steps against the preset's own budget."""
    from experiments.cli import build_config

    c = build_config("spread", "irat", None, 50_000_000, None, "paper",
                     {"n_envs": 200, "rollout_len": 500})
    assert c.total_steps == 50_000_000 and c.eval_every == 25
