"""The sensitivity table: each setting changes exactly its own departure from the paper
configuration, and the table reads the run folders (paired change from ``paper``)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from experiments import runfolder, sensitivity

CHANGED = {"paper": set(), "kl_mean": {"kl_reduction"}, "sigma_zero_to_xi": {"sigma_clip"},
           "popart_reference": {"value_norm"},
           "short_scaled": {"scale_schedules", "total_steps"}}


@pytest.mark.parametrize("scenario", ["spread", "multiwalker"])
def test_each_setting_changes_only_its_departure(scenario):
    paper = sensitivity.setting_config(scenario, "irat", None, None, "paper")
    assert paper.kl_reduction == "sum" and paper.value_norm == "popart"
    assert not paper.scale_schedules
    for setting, fields in CHANGED.items():
        c = sensitivity.setting_config(scenario, "irat", None, None, setting)
        diff = {f.name for f in dataclasses.fields(c)
                if getattr(c, f.name) != getattr(paper, f.name)}
        assert diff == fields, setting
    short = sensitivity.setting_config(scenario, "irat", None, None, "short_scaled")
    assert short.total_steps == paper.total_steps // 4


def test_table_gives_the_paired_change_from_paper(tmp_path):
    def write(setting, values, evals=11, status="complete"):  # evaluations at 0, 10, ... steps
        rows = [{"seed": s, "eval": e, "update": e, "env_steps": 10 * e,
                 "eval/team_return": values[s]} for s in range(2) for e in range(evals)]
        run_dir = tmp_path / setting / "irat"
        run_dir.mkdir(parents=True)
        runfolder.write_csv(run_dir / "metrics.csv", rows)
        if status:
            (run_dir / "summary.json").write_text(json.dumps({"status": status}))

    write("paper", [2.0, 4.0])
    write("kl_mean", [3.0, 6.0])  # changes +1 and +2: mean +1.5
    write("popart_reference", [1.0, 1.0], evals=5, status=None)  # stopped at 40 steps
    out = sensitivity.table(tmp_path)
    assert "| paper | irat | 100 | 2 | 3.00 ±" in out
    assert "| kl_mean | irat | 100 | 2 | 4.50 ±" in out and "| +1.50 ±" in out
    assert "| popart_reference | irat | 40 (unfinished) | 2 | 1.00 ±" in out
