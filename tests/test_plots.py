"""Run comparison: evaluation points with wall-clock, time to a return level, the plot."""

import csv

from alda.cli import main
from alda.report.curves import eval_points, seconds_to_step, step_clock, time_to_level


def write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)


def fake_run(root, name, evals, train, with_elapsed=False):
    run = root / name
    run.mkdir()
    rows = [{"step": 0, "suite": "train", "policy": "random", "return_mean": 100.0}]
    for step, ret, *elapsed in evals:
        row = {"step": step, "suite": "train", "policy": "agent", "return_mean": ret}
        if with_elapsed:
            row["elapsed_s"] = elapsed[0]
        rows.append(row)
        rows.append({**row, "suite": "color_hard", "return_mean": ret / 2})
    write_csv(run / "eval.csv", rows)
    write_csv(run / "train.csv", [{"step": s, "elapsed_s": e} for s, e in train])
    return run


def test_eval_points_interpolate_wall_clock_and_skip_other_policies(tmp_path):
    run = fake_run(tmp_path, "a", [(0, 300.0), (100, 500.0), (200, 900.0)],
                   train=[(50, 60.0), (150, 180.0), (250, 300.0)])
    # step 100 lies halfway between the logs at 50 (60 s) and 150 (180 s): 120 s.
    assert eval_points(run) == [(0, 0.0, 300.0), (100, 120.0, 500.0), (200, 240.0, 900.0)]
    assert [p[2] for p in eval_points(run, "color_hard")] == [150.0, 250.0, 450.0]
    assert time_to_level(eval_points(run), 800) == (200, 240.0)
    assert time_to_level(eval_points(run), 950) is None


def test_eval_rows_own_elapsed_wins(tmp_path):
    run = fake_run(tmp_path, "b", [(0, 300.0, 5.0), (100, 850.0, 42.0)],
                   train=[(50, 60.0)], with_elapsed=True)
    assert time_to_level(eval_points(run), 800) == (100, 42.0)


def test_compare_command_prints_the_table_and_writes_the_plot(tmp_path, capsys):
    slow = fake_run(tmp_path, "slow", [(0, 300.0), (200, 820.0)], train=[(200, 600.0)])
    fast = fake_run(tmp_path, "fast", [(0, 300.0), (200, 830.0)], train=[(200, 300.0)])
    out = tmp_path / "cmp.png"
    assert main(["compare", str(slow), str(fast), "--labels", "fp32,bf16",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    # Both logged step 200 last, so the pace column is the wall-clock at step 200.
    assert "| min to step 200 |" in text
    assert "| fp32 | 2 | 820.0 | step 200, 10.0 min | 10.0 |" in text
    assert "| bf16 | 2 | 830.0 | step 200, 5.0 min | 5.0 |" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_seconds_to_step_interpolates_and_says_when_a_run_never_got_there(tmp_path):
    run = fake_run(tmp_path, "a", [(0, 300.0)], train=[(100, 50.0), (300, 250.0)])
    clock = step_clock(run)
    assert seconds_to_step(clock, 200) == 150.0  # halfway between the two log rows
    assert seconds_to_step(clock, 50) == 25.0  # from the start (step 0 at 0 s)
    assert seconds_to_step(clock, 301) is None


def test_compare_pace_is_taken_at_the_shortest_runs_last_step(tmp_path, capsys):
    short = fake_run(tmp_path, "short", [(0, 300.0)], train=[(100, 80.0), (200, 160.0)])
    long = fake_run(tmp_path, "long", [(0, 300.0)], train=[(200, 60.0), (400, 120.0)])
    assert main(["compare", str(short), str(long), "--out", str(tmp_path / "c.png")]) == 0
    text = capsys.readouterr().out
    assert "| min to step 200 |" in text
    assert "| short | 1 | 300.0 | not reached | 2.7 |" in text
    assert "| long | 1 | 300.0 | not reached | 1.0 |" in text


def test_compare_refuses_a_directory_that_is_not_a_run(tmp_path, capsys):
    assert main(["compare", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_compare_draws_each_run_in_its_agents_colour():
    from alda.report.curves import AGENT_COLOURS, SPARE_COLOURS, comparison_colours

    colours = comparison_colours({"b: alda bf16": "alda", "a: alda fp32": "alda",
                                  "sac+ae": "sac_ae", "mine": None})
    # the first ALDA run in label order takes ALDA's colour, the second a spare one
    assert colours["a: alda fp32"] == AGENT_COLOURS["alda"]
    assert colours["b: alda bf16"] in SPARE_COLOURS
    assert colours["sac+ae"] == AGENT_COLOURS["sac_ae"]
    assert colours["mine"] in SPARE_COLOURS and colours["mine"] != colours["b: alda bf16"]
