"""The aggregate across scenarios: probability of improvement and IQM against hand-worked
values, and the stratified bootstrap's intervals as properties (they hold the point estimate,
stay in [0, 1], and collapse when every resample gives the same value)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from experiments import aggregate


def test_probability_of_improvement_by_hand():
    # scenario 1: pairs (1,0) (1,3) (2,0) (2,3) -> wins 1, 0, 1, 0 = 0.5
    # scenario 2: (5,5) tie = 0.5, (5,4) win -> 0.75;  mean over scenarios 0.625
    p = aggregate.probability_of_improvement([[1, 2], [5]], [[0, 3], [5, 4]])
    assert p == pytest.approx(0.625)


def test_iqm_is_the_mean_of_the_middle_half():
    assert aggregate.iqm(np.arange(1, 9)) == pytest.approx((3 + 4 + 5 + 6) / 4)


def test_iqm_weighs_each_scenario_the_same():
    # scenario A: 0 and 0.4, a quarter of the weight each; scenario B: four runs at 1, an
    # eighth each. Sorted: 0 (0-0.25), 0.4 (0.25-0.5), 1 (0.5-1); the middle half is 0.4
    # over 0.25-0.5 and 1 over 0.5-0.75: (0.25 * 0.4 + 0.25 * 1) / 0.5 = 0.7. Pooling the
    # six runs unweighted would give trim_mean([0, 0.4, 1, 1, 1, 1], 0.25) = 0.85.
    assert aggregate.iqm([[0.0, 0.4], [1.0] * 4]) == pytest.approx(0.7)
    # so a scenario's runs repeated leave it where it was
    a, b = [0.1, 0.5, 0.9], [0.2, 0.3, 0.8]
    assert aggregate.iqm([a, b * 3]) == pytest.approx(aggregate.iqm([a, b]))


def test_iqm_with_equal_counts_is_scipys_trimmed_mean_of_the_pooled_runs():
    from scipy.stats import trim_mean

    rng = np.random.default_rng(1)
    for n_tasks, n_runs in ((9, 4), (3, 8), (2, 2)):
        tasks = list(rng.random((n_tasks, n_runs)))
        assert aggregate.iqm(tasks) == pytest.approx(trim_mean(np.concatenate(tasks), 0.25))


def test_normalise_is_min_max_over_all_methods_of_a_scenario():
    out = aggregate.normalise({"a": np.array([2.0, 4.0]), "b": np.array([6.0])})
    np.testing.assert_allclose(out["a"], [0.0, 0.5])
    np.testing.assert_allclose(out["b"], [1.0])


def test_intervals_hold_the_estimate_and_stay_in_range():
    rng = np.random.default_rng(0)
    xs = [rng.random(5), rng.random(4)]
    ys = [rng.random(5) * 0.8, rng.random(4) * 0.8]
    p, lo, hi = aggregate.poi_interval(xs, ys)
    assert 0.0 <= lo <= p <= hi <= 1.0 and hi > lo
    q, lo, hi = aggregate.iqm_interval(xs)
    assert 0.0 <= lo <= q <= hi <= 1.0
    # IRAT above every baseline run in every scenario: every resample gives 1
    p, lo, hi = aggregate.poi_interval([np.array([2.0, 3.0])], [np.array([0.0, 1.0])])
    assert (p, lo, hi) == (1.0, 1.0, 1.0)


def test_one_run_gives_no_interval_rather_than_an_error():
    p, lo, hi = aggregate.poi_interval([np.array([2.0])], [np.array([0.0, 1.0])])
    assert p == 1.0 and np.isnan(lo) and np.isnan(hi)


def _complete_run(run_dir, scenario, steps, finals):
    """A finished run folder whose seeds' team return is ``finals[s]`` at every evaluation."""
    from experiments import runfolder

    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(
        {"config": {"scenario": scenario, "action": "continuous"},
         "seeds": list(range(len(finals)))}))
    (run_dir / "summary.json").write_text(json.dumps({"status": "complete"}))
    rows = [{"seed": s, "eval": e, "env_steps": steps * e // 10, "eval/team_return": v,
             "eval/team_return_individual_policy": v, "eval/exp_individual_reward": 1.0}
            for s, v in enumerate(finals) for e in range(11)]
    runfolder.write_csv(run_dir / "metrics.csv", rows)


def test_aggregate_pools_scenarios_at_the_same_fraction_of_their_paper_budget(tmp_path):
    """2M steps of Spread and 6M of Multiwalker are both the paper's budget and are pooled;
    Attack at 500k (a quarter of its budget) is left out, not mixed in."""
    _complete_run(tmp_path / "spread-continuous" / "irat", "spread", 2_000_000, [3.0, 5.0])
    _complete_run(tmp_path / "spread-continuous" / "ir", "spread", 2_000_000, [1.0, 1.0])
    _complete_run(tmp_path / "multiwalker-continuous" / "irat", "multiwalker", 6_000_000,
                  [-10.0, 30.0])
    _complete_run(tmp_path / "multiwalker-continuous" / "ir", "multiwalker", 6_000_000,
                  [10.0, -10.0])
    _complete_run(tmp_path / "attack-continuous" / "irat", "attack", 500_000, [9.0, 9.0])
    _complete_run(tmp_path / "attack-continuous" / "ir", "attack", 500_000, [0.0, 0.0])
    scenarios, by_method, b = aggregate.collect(tmp_path)
    assert scenarios == ["multiwalker-continuous", "spread-continuous"] and b == 1.0
    # min-max per scenario: Spread 1..5, Multiwalker -10..30
    np.testing.assert_allclose(by_method["irat"][0], [0.0, 1.0])
    np.testing.assert_allclose(by_method["ir"][0], [0.5, 0.0])
    np.testing.assert_allclose(by_method["irat"][1], [0.5, 1.0])
    np.testing.assert_allclose(by_method["ir"][1], [0.0, 0.0])
    assert "at the paper's budget each: multiwalker-continuous, spread-continuous" in (
        aggregate.table(tmp_path))
    assert aggregate.describe(0.25) == "0.25 of the paper's budget"


def test_tables_of_several_folders_end_with_one_aggregate_over_all(tmp_path, capsys):
    """``reproduce --tables A B``: each folder's tables, then one aggregate over both."""
    from experiments import reproduce

    a, b = tmp_path / "results-2m", tmp_path / "results-smax"
    for folder, scenario, steps in ((a, "spread", 2_000_000), (b, "multiwalker", 6_000_000)):
        _complete_run(folder / f"{scenario}-continuous" / "irat", scenario, steps, [3.0, 5.0])
        _complete_run(folder / f"{scenario}-continuous" / "ir", scenario, steps, [1.0, 2.0])
    assert aggregate.collect([a, b])[0] == ["spread-continuous", "multiwalker-continuous"]
    assert reproduce.main(["--tables", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "## results-2m/spread-continuous: 2 seeds" in out
    assert "## results-smax/multiwalker-continuous: 2 seeds" in out
    assert out.count("## Aggregate") == 1 and "Aggregate over 2 scenario(s)" in out
    # every IRAT run (3, 5) above every IR run (1, 2) in both scenarios: P(irat > ir) = 1
    assert "| ir | " in out and "| 1.00 [1.00, 1.00] |" in out
    assert reproduce.main(["--tables", str(a), str(tmp_path / "missing")]) == 2
    assert reproduce.main(["--figures", str(a), str(b)]) == 0
    assert (a / "aggregate.png").stat().st_size > 0 and not (b / "aggregate.png").exists()


def test_tables_count_the_cross_pairs_behind_every_seed_above_every_seed(tmp_path, capsys):
    """Each comparison's per-seed table: the main table's final returns seed by seed, and in
    how many (IRAT seed, baseline seed) pairs IRAT is higher, ties counted apart. Worked by
    hand: IRAT (3, 5) against IR (1, 4, 5) wins 3 > 1, 5 > 1, 5 > 4 and ties 5 = 5."""
    from experiments import reproduce

    cmp_dir = tmp_path / "spread-continuous"
    _complete_run(cmp_dir / "irat", "spread", 2_000_000, [3.0, 5.0])
    _complete_run(cmp_dir / "ir", "spread", 2_000_000, [1.0, 4.0, 5.0])
    _complete_run(cmp_dir / "tr", "spread", 2_000_000, [0.0, 0.0])
    assert reproduce.main(["--tables", str(cmp_dir)]) == 0
    out = capsys.readouterr().out
    assert "### spread-continuous: per seed, team return over the last tenth (pi_T)" in out
    assert "| method | seed 0 | seed 1 | seed 2 | irat higher, cross pairs |" in out
    assert "| irat | 3.00 | 5.00 |  | - |" in out
    assert "| ir | 1.00 | 4.00 | 5.00 | 3 of 6 (1 level) |" in out
    assert "| tr | 0.00 | 0.00 |  | 4 of 4 |" in out
    # without IRAT there is nothing to count against
    shutil.rmtree(cmp_dir / "irat")
    assert reproduce.main(["--tables", str(cmp_dir)]) == 0
    assert "per seed" not in capsys.readouterr().out


def test_windows_average_each_tenth_of_the_run_start_excluded_end_included(tmp_path, capsys):
    """``--tables --windows``: evaluations every 100k of a 2M run, the value at evaluation e
    being e for seed 0 and 10 * e for seed 1. Window i, (200k * i, 200k * (i + 1)], holds
    evaluations 2i + 1 and 2i + 2, so its mean is 2i + 1.5 (times 10); evaluation 0, before
    training, is in none."""
    from experiments import reproduce, runfolder

    run_dir = tmp_path / "spread-continuous" / "irat"
    _complete_run(run_dir, "spread", 2_000_000, [0.0, 0.0])
    runfolder.write_csv(run_dir / "metrics.csv", [
        {"seed": s, "eval": e, "env_steps": 100_000 * e, "eval/team_return": k * e,
         "eval/team_return_individual_policy": 0.0, "eval/exp_individual_reward": 1.0}
        for s, k in ((0, 1.0), (1, 10.0)) for e in range(21)])
    assert reproduce.main(["--tables", str(tmp_path), "--windows"]) == 0
    out = capsys.readouterr().out
    assert "#### spread-continuous/irat: eval/team_return, each seed's mean per tenth" in out
    assert "| seed | 0-200k | 200k-400k | 400k-600k |" in out and "| 1.8M-2M |" in out
    # seed 1 reaches 200, so the table keeps one digit as the main table does
    assert "| 0 | 1.5 | 3.5 | 5.5 | 7.5 | 9.5 | 11.5 | 13.5 | 15.5 | 17.5 | 19.5 |" in out
    assert "| 1 | 15.0 | 35.0 | 55.0 |" in out
    for bad in (["--windows"], ["--tables", str(tmp_path), "--windows", "eval/nope"]):
        with pytest.raises(SystemExit) as stop:  # one line naming the value and the choices
            reproduce.main(bad)
        assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "--windows eval/team_return: only with --tables" in err
    assert "invalid choice: 'eval/nope'" in err and "'eval/exp_individual_reward'" in err


def test_each_budget_with_two_scenarios_gets_its_own_aggregate(tmp_path):
    """Two scenarios at the paper's budget and two at a quarter of it: two aggregates, each
    over its own pair, never one over all four."""
    for scenario, steps in (("spread", 2_000_000), ("attack", 2_000_000),
                            ("predator_prey", 500_000), ("multiwalker", 1_500_000)):
        for method, finals in (("irat", [3.0, 5.0]), ("ir", [1.0, 2.0])):
            _complete_run(tmp_path / f"{scenario}-continuous" / method, scenario, steps, finals)
    text = aggregate.table(tmp_path)
    assert text.count("## Aggregate") == 2
    assert ("over 2 scenario(s) at 0.25 of the paper's budget each: "
            "multiwalker-continuous, predator_prey-continuous") in text
    assert ("over 2 scenario(s) at the paper's budget each: attack-continuous, "
            "spread-continuous") in text


def test_one_folder_of_result_folders_prints_the_whole_page(tmp_path, capsys):
    """``reproduce --tables docs/results``: the result folders below it at any depth, the
    sensitivity table whole, and each scenario once per budget in the aggregate (the folder
    with the most seeds: the 8 pooled, not seeds 0-3 again)."""
    from experiments import reproduce, runfolder

    root = tmp_path / "results"
    for scenario, steps in (("spread", 2_000_000), ("multiwalker", 6_000_000)):
        _complete_run(root / "paper" / f"{scenario}-continuous" / "irat", scenario, steps,
                      [3.0, 5.0])
        _complete_run(root / "paper" / f"{scenario}-continuous" / "ir", scenario, steps,
                      [4.0, 6.0])
    # the same Spread with 4 seeds, where IRAT is ahead: the aggregate takes this one
    _complete_run(root / "paper-8seeds" / "spread-continuous" / "irat", "spread", 2_000_000,
                  [3.0, 5.0, 7.0, 9.0])
    _complete_run(root / "paper-8seeds" / "spread-continuous" / "ir", "spread", 2_000_000,
                  [1.0, 1.0, 1.0, 1.0])
    for scenario in ("attack", "predator_prey"):
        for method, finals in (("irat", [3.0, 5.0]), ("ir", [1.0, 2.0])):
            _complete_run(root / "cpu-500k" / f"{scenario}-continuous" / method, scenario,
                          500_000, finals)
    _complete_run(root / "sensitivity" / "spread-continuous" / "paper" / "irat", "spread",
                  2_000_000, [3.0, 5.0])
    _complete_run(root / "sensitivity" / "spread-continuous" / "kl_mean" / "irat", "spread",
                  2_000_000, [2.0, 5.0])
    # checkpoints inside a run folder are not searched
    (root / "paper" / "spread-continuous" / "irat" / "checkpoints" / "block_000001").mkdir(
        parents=True)
    assert [p.relative_to(root).as_posix() for p in runfolder.comparisons([root])] == [
        "cpu-500k/attack-continuous", "cpu-500k/predator_prey-continuous",
        "paper/multiwalker-continuous", "paper/spread-continuous",
        "paper-8seeds/spread-continuous", "sensitivity/spread-continuous/kl_mean",
        "sensitivity/spread-continuous/paper"]
    assert reproduce.main(["--tables", str(root)]) == 0
    out = capsys.readouterr().out
    for name in ("cpu-500k/attack-continuous: 2 seeds", "paper/spread-continuous: 2 seeds",
                 "paper-8seeds/spread-continuous: 4 seeds",
                 "sensitivity/spread-continuous: the sensitivity table"):
        assert f"## {name}" in out, name
    assert "| kl_mean | irat | 2,000,000 | 2 | 3.50 ± " in out  # (2 + 5) / 2
    assert out.count("## Aggregate") == 2
    assert ("Aggregate over 2 scenario(s) at the paper's budget each: multiwalker-continuous, "
            "spread-continuous") in out
    scenarios, by_method, b = aggregate.collect(root, at=1.0)
    # Spread from paper-8seeds: min-max over 1..9, IRAT's 4 seeds
    np.testing.assert_allclose(by_method["irat"][scenarios.index("spread-continuous")],
                               [0.25, 0.5, 0.75, 1.0])
    assert reproduce.main(["--figures", str(root)]) == 0
    assert (root / "aggregate.png").stat().st_size > 0
    assert (root / "aggregate-0.25.png").stat().st_size > 0
