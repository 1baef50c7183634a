"""`alda report` on hostile input: eval.csv cells that are not returns a task can give
(nan, inf, cut-off rows, duplicated keys, returns outside [0, 1000]), one run given twice
(a symlink, a copy, a sweep root and a run inside it), and an output folder on a full or
read-only disk. Each is one AldaError naming the place, and nothing half-written is left."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import matplotlib.figure
import pytest
import yaml

from alda.cli import main
from alda.errors import AldaError
from alda.report.command import report
from alda.report.runs import load_run, return_range

HEADER = "step,suite,policy,return_mean,return_std,episodes,elapsed_s"
GOOD = ["0,train,random,275.8,40.5,10,28.3",
        "0,train,agent,327.9,12.4,10,262.5",
        "0,color_hard,agent,338.3,22.9,10,262.5",
        "1000,train,agent,600.0,30.0,10,400.1",
        "1000,color_hard,agent,500.0,30.0,10,400.1"]


def write_run(root: Path, name: str, rows: list[str] | None = None, seed: int = 1,
              agent: str = "alda", started: str | None = None) -> Path:
    """A run directory: config.yaml, eval.csv of HEADER and `rows` (GOOD by default), and
    with `started` a meta.json recording that start."""
    run = root / name
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(
        {"agent_name": agent, "env": {"task": "cartpole-balance", "action_repeat": 8},
         "train": {"seed": seed}}))
    (run / "eval.csv").write_text("\n".join([HEADER, *(GOOD if rows is None else rows)])
                                  + "\n")
    if started is not None:
        (run / "meta.json").write_text(json.dumps(
            {"command": f"alda train --out {run}", "seed": seed, "host": "vm",
             "started": started}))
    return run


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("alda: error: ") and err.count("\n") == 1, err
    return err


# ------------------------------------------------------------------ 1. eval.csv cells


def test_the_return_range_is_the_episode_length_in_simulator_steps():
    from alda.envs.dmc import EPISODE_SIM_STEPS

    assert return_range("cartpole-balance") == (0.0, float(EPISODE_SIM_STEPS)) == (0, 1000)


# (the bad row, put at line 7 after the header and GOOD, the message after "line 7: ")
BAD_ROWS = [
    ("2000,train,agent,nan,0,10,500", "return 'nan' is not a finite number"),
    ("2000,train,agent,-inf,0,10,500", "return '-inf' is not a finite number"),
    ("2000,train,agent,inf,0,10,500", "return 'inf' is not a finite number"),
    ("2000,train,agent,,0,10,500", "return '' is not a finite number"),
    ("2000,train,agent,lots,0,10,500", "return 'lots' is not a finite number"),
    ("2000,train,agent,-99999,0,10,500",
     "return '-99999' lies outside [0, 1000], the returns cartpole-balance can give"),
    ("2000,train,agent,1000.5,0,10,500", "return '1000.5' lies outside [0, 1000]"),
    ("2000,train,random,-1,0,10,500", "return '-1' lies outside [0, 1000]"),
    ("60,train,agent,322", "4 fields where the header has 7 ('60,train,agent,322'): a row "
                           "cut off"),
    ("2000,train,agent,322,1,10,500,9", "8 fields where the header has 7"),
    ("1000,train,agent,700.0,30.0,10,400.1",
     "step 1000, suite train, policy agent is logged twice (first at line 5)"),
    ("0,train,random,275.8,40.5,10,28.3",
     "step 0, suite train, policy random is logged twice (first at line 2)"),
    ("2000.5,train,agent,322,1,10,500", "step '2000.5' is not a whole number >= 0"),
    ("-8,train,agent,322,1,10,500", "step '-8' is not a whole number >= 0"),
    ("nan,train,agent,322,1,10,500", "step 'nan' is not a whole number >= 0"),
    ("2000,,agent,322,1,10,500", "the suite is empty"),
]


@pytest.mark.parametrize("row, message", BAD_ROWS)
def test_a_bad_eval_row_is_one_error_naming_the_file_line_and_cell(tmp_path, row, message):
    run = write_run(tmp_path, "x", [*GOOD, row])
    with pytest.raises(AldaError) as info:
        load_run(run)
    assert str(info.value).startswith(f"{run / 'eval.csv'} line 7: {message}"), info.value


def test_a_cut_off_last_row_without_its_newline_is_named_not_dropped(tmp_path):
    """A run killed while writing its last row: the file ends mid-row, without a newline."""
    run = write_run(tmp_path, "x")
    with open(run / "eval.csv", "a") as f:
        f.write("2000,train,agent,32")
    with pytest.raises(AldaError, match=r"eval.csv line 7: 4 fields where the header has 7 "
                                        r"\('2000,train,agent,32'\)"):
        load_run(run)


def test_the_report_cli_refuses_minus_inf_before_writing_anything(tmp_path, capsys):
    """-inf used to reach matplotlib ("Axis limits cannot be NaN or Inf") and leave an
    empty output folder behind."""
    run = write_run(tmp_path, "x", [*GOOD, "2000,train,agent,-inf,0,10,500"])
    out = tmp_path / "rep"
    assert main(["report", str(run), "--out", str(out)]) == 2
    assert f"{run / 'eval.csv'} line 7: return '-inf' is not a finite number" in \
        one_error_line(capsys)
    assert not out.exists()


def test_a_header_without_the_columns_the_report_reads_is_named(tmp_path):
    run = write_run(tmp_path, "x")
    (run / "eval.csv").write_text("step,suite,policy,return\n0,train,agent,1\n")
    with pytest.raises(AldaError, match=r"eval.csv line 1: the header .* has no "
                                        r"return_mean column"):
        load_run(run)


def test_returns_at_the_ends_of_the_range_and_blank_lines_are_accepted(tmp_path):
    run = write_run(tmp_path, "x", [*GOOD, "", "2000,train,agent,1000,0,10,500",
                                    "2000,color_hard,agent,0,0,10,500"])
    loaded = load_run(run)
    assert loaded.evals["train"] == {0: 327.9, 1000: 600.0, 2000: 1000.0}
    assert loaded.evals["color_hard"][2000] == 0.0 and loaded.random == {"train": 275.8}


def test_the_same_step_on_another_suite_or_policy_is_no_duplicate(tmp_path):
    run = write_run(tmp_path, "x", [*GOOD, "1000,train,random,280,1,10,500"])
    assert load_run(run).evals["train"][1000] == 600.0


# ------------------------------------------------------------ 2. one run given twice


def test_a_symlink_to_a_run_is_not_a_second_seed(tmp_path):
    run = write_run(tmp_path, "a")
    link = tmp_path / "link"
    link.symlink_to(run, target_is_directory=True)
    with pytest.raises(AldaError) as info:
        report([run, link], tmp_path / "rep")
    assert f"{run} and {link} are one run directory ({run.resolve()}) given twice" in \
        str(info.value)
    assert not (tmp_path / "rep").exists()


def test_a_run_given_twice_by_another_spelling_or_through_its_sweep_root(tmp_path):
    run = write_run(tmp_path / "sweep", "a")
    with pytest.raises(AldaError, match="given twice"):
        report([run, tmp_path / "sweep" / ".." / "sweep" / "a"], tmp_path / "rep")
    with pytest.raises(AldaError, match="given twice"):
        report([tmp_path / "sweep", run], tmp_path / "rep")


def test_a_copy_of_a_run_is_not_a_second_seed(tmp_path):
    run = write_run(tmp_path, "a")
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    with pytest.raises(AldaError) as info:
        report([run, copy], tmp_path / "rep")
    assert f"{run} and {copy} are one run (task cartpole-balance, agent alda, seed 1, " \
        "identical eval.csv)" in str(info.value)


def test_a_copy_trained_on_is_known_by_its_start_in_meta_json(tmp_path):
    """A copy taken mid-run and trained on: eval.csv differs, meta.json's start does not."""
    run = write_run(tmp_path, "a", started="2026-12-17T01:56:34+0000")
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    with open(copy / "eval.csv", "a") as f:
        f.write("2000,train,agent,700.0,30.0,10,500.1\n")
    with pytest.raises(AldaError) as info:
        report([run, copy], tmp_path / "rep")
    assert (f"{run} and {copy} are one run (task cartpole-balance, agent alda, seed 1, "
            "meta.json: both started 2026-12-17T01:56:34+0000)") in str(info.value)


def test_distinct_runs_still_count_each(tmp_path):
    """Two seeds with identical returns, and one seed run twice with its own start (a
    rerun, not a copy): neither is refused."""
    a = write_run(tmp_path, "a", seed=1, started="2026-12-17T01:56:34+0000")
    b = write_run(tmp_path, "b", seed=2, started="2026-12-17T01:56:34+0000")
    c = write_run(tmp_path, "c", seed=1, rows=[*GOOD[:-1], "1000,color_hard,agent,501,1,10,4"],
                  started="2026-12-18T09:00:00+0000")
    assert report([a, b, c], tmp_path / "rep", reps=50)["runs"] == 3


def test_two_runs_not_evaluated_yet_are_not_taken_for_copies(tmp_path):
    a = write_run(tmp_path, "a", rows=[])
    b = write_run(tmp_path, "b", rows=[])
    c = write_run(tmp_path, "c", seed=2)
    assert report([a, b, c], tmp_path / "rep", reps=50)["loaded"] == 3


# --------------------------------------------------------- 3. a full or read-only disk


def leftovers(out: Path) -> list[str]:
    """Files in `out` that a failed write must not leave: empty or temporary ones."""
    return sorted(p.name for p in out.iterdir()
                  if p.stat().st_size == 0 or p.name.startswith("."))


def test_a_full_disk_at_the_figure_is_one_error_and_no_empty_png(tmp_path, monkeypatch,
                                                                capsys):
    run = write_run(tmp_path, "a")
    out = tmp_path / "rep"

    def full(self, fname, *args, **kwargs):
        Path(fname).write_bytes(b"")  # PIL opened the file, then the disk filled up
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    assert main(["report", str(run), "--out", str(out)]) == 2
    err = one_error_line(capsys)
    assert f"cannot write the report into {out} (writing cartpole-balance.png): the disk " \
        "is full; free some space or give an --out on another disk" in err
    assert leftovers(out) == [] and not (out / "cartpole-balance.png").exists()


def test_a_full_disk_at_a_table_keeps_the_earlier_report_whole(tmp_path, monkeypatch):
    """report.md of an earlier report stays as it was (the new one goes through a
    temporary file renamed over it), and no 0-byte table is left."""
    run = write_run(tmp_path, "a")
    out = tmp_path / "rep"
    report([run], out, reps=50)
    before = (out / "report.md").read_text()
    write_text = Path.write_text

    def full(self, data, *args, **kwargs):
        if self.parent == out:
            write_text(self, data[: len(data) // 2], *args, **kwargs)  # part of it
            raise OSError(errno.ENOSPC, "No space left on device")
        return write_text(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(AldaError) as info:
        report([run], out, reps=50)
    assert f"cannot write the report into {out} (writing final_returns.csv): the disk is " \
        "full" in str(info.value)
    monkeypatch.undo()
    assert leftovers(out) == [] and (out / "report.md").read_text() == before


def test_a_read_only_output_folder_is_one_error_naming_it(tmp_path, monkeypatch):
    run = write_run(tmp_path, "a")
    out = tmp_path / "rep"

    def read_only(self, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(Path, "mkdir", read_only)
    with pytest.raises(AldaError) as info:
        report([run], out, reps=50)
    assert f"cannot write the report into {out}: it is on a read-only file system" in \
        str(info.value)


def test_a_run_config_with_a_yaml_alias_bomb_is_refused_quickly(tmp_path):
    run = write_run(tmp_path, "bomb")
    lines = ['a0: &a0 ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    lines += [f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
              f"*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}]" for i in range(1, 9)]
    (run / "config.yaml").write_text("\n".join(lines + ["note: *a8", ""]))
    with pytest.raises(AldaError, match="aliases") as err:
        load_run(run)
    assert len(str(err.value)) < 300
