"""Hostile config and sweep files and command lines (a review of what a mistaken or
malicious input does): YAML alias bombs are refused in well under a second, an error
quotes at most a bounded piece of a value, an empty or directory --config is named as
such, `alda sweep --check` checks this machine's GPUs as the sweep does, step counts have
a sane ceiling, and every printed resume command pastes into a shell
(docs/reliability.md, "Nothing lost, nothing silently wrong")."""

from __future__ import annotations

import re
import shlex
import time
from types import SimpleNamespace

import pytest

from alda.cli import main
from alda.config import dump_yaml, load_preset, load_yaml, to_dict
from alda.errors import AldaError, quoted, resume_command, shorten
from alda.run.loop import make_config

SWEEP = "tasks: [cartpole-balance]\nagents: [alda]\nseeds: [1]\n"


def bomb(levels: int = 7, width: int = 10) -> str:
    """A billion-laughs YAML under `note:`: `width ** levels` items (10**7 by default)
    from a dozen lines."""
    lines = ["l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]")
    lines.append("note: [" + ", ".join([f"*l{levels - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("alda: error: ") and err.count("\n") == 1, err[:2000]
    return err


# ------------------------------------------------------------------ 1. alias bombs


def test_an_alias_bomb_in_a_config_file_is_refused_at_once_with_a_short_message(
        tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(bomb())
    start = time.process_time()
    assert main(["train", "--config", str(path), "--out", str(tmp_path / "run")]) == 2
    assert time.process_time() - start < 1.0
    err = one_error_line(capsys)
    assert len(err) < 300 and f"config {path} line 1: YAML anchors (&l0)" in err
    assert "write the value out" in err and not (tmp_path / "run").exists()


def test_an_alias_alone_is_refused_naming_the_file_and_line(tmp_path):
    path = tmp_path / "alias.yaml"
    path.write_text("agent_name: alda\nnote: *missing\n")
    with pytest.raises(AldaError, match=re.escape(
            f"config {path} line 2: YAML aliases (*missing) are not accepted in alda "
            "config files; write the value out")):
        load_preset(str(path))


def test_an_alias_bomb_in_a_sweep_file_is_refused_at_once(tmp_path):
    from alda.sweep.spec import load_sweep

    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP + bomb().replace("note:", "settings:\n  note:"))
    start = time.process_time()
    with pytest.raises(AldaError, match=re.escape(f"{path} line 4: YAML anchors (&l0)")) \
            as err:
        load_sweep(path)
    assert time.process_time() - start < 1.0 and len(str(err.value)) < 300


def test_an_alias_bomb_in_a_runs_config_yaml_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(dump_yaml(to_dict(make_config("cpu"))) + bomb())
    start = time.process_time()
    assert main(["train", "--resume", str(run)]) == 2
    assert time.process_time() - start < 1.0
    err = one_error_line(capsys)
    assert len(err) < 300 and f"{run / 'config.yaml'} line" in err and "YAML anchors" in err


def test_python_object_tags_are_still_refused(tmp_path):
    path = tmp_path / "tag.yaml"
    path.write_text("note: !!python/object/apply:os.system [echo hi]\n")
    with pytest.raises(AldaError, match="is not valid YAML: could not determine a "
                                        "constructor for the tag .*python/object.* .line 1"):
        load_preset(str(path))


def test_what_alda_writes_it_reads_back_and_an_override_with_an_anchor_is_text():
    shared = [1, 2]
    text = dump_yaml({"a": shared, "b": shared})  # the same list twice: no &id001/*id001
    assert "&" not in text and load_yaml(text, "x") == {"a": [1, 2], "b": [1, 2]}
    cfg = make_config("cpu", ["note=&a [*a]", "train.seed=1"])
    assert cfg.note == "&a [*a]"
    # A number YAML reads but Python cannot hold is one error, not a traceback.
    with pytest.raises(AldaError, match="a value YAML cannot read"):
        load_yaml("train:\n  steps: " + "9" * 5000 + "\n", "config x.yaml")


# ---------------------------------------------------------- 1b. bounded quotations


def test_quoted_and_shorten_cap_a_value_with_its_length():
    assert quoted("abc") == "'abc'" and quoted(-3) == "-3"
    long = quoted(list(range(100_000)))
    assert len(long) < 120 and long.endswith(f"... ({len(repr(list(range(100_000))))} "
                                             "characters)")
    assert shorten("x" * 81) == "x" * 80 + "... (81 characters)"


@pytest.mark.parametrize("write, args, limit", [
    # a type error quoting a long list
    (lambda p: p.write_text("note: [" + ", ".join(["abcdef"] * 20_000) + "]\n"), [], 300),
    # a long unknown key: its did-you-mean lists the section's 24 keys, not the key
    (lambda p: p.write_text("train:\n  " + "stepz" * 200 + ": 3\n"), [], 600),
    # a long key YAML does not take as a key: one line still
    (lambda p: p.write_text("train:\n  " + "stepz" * 20_000 + ": 3\n"), [], 300),
    # an unknown agent of a megabyte's name
    (lambda p: p.write_text("agent_name: " + "a" * 1_000_000 + "\n"), [], 400),
    # a long value on the command line
    (lambda p: p.write_text("agent_name: alda\n"), ["train.steps=" + "x" * 100_000], 300),
    (lambda p: p.write_text("agent_name: alda\n"), ["train.steps=" + "9" * 4000], 300),
    (lambda p: p.write_text("agent_name: alda\n"), ["train.time_limit_min=1" + "0" * 400],
     300),
])
def test_an_error_quoting_a_long_value_is_short(tmp_path, capsys, write, args, limit):
    path = tmp_path / "long.yaml"
    write(path)
    start = time.process_time()
    assert main(["train", "--config", str(path), "--out", str(tmp_path / "run"),
                 *args]) == 2
    assert time.process_time() - start < 2.0
    err = one_error_line(capsys).replace(str(path), "FILE")
    assert len(err) < limit, err[:1000]
    assert "characters)" in err or "must be" in err or "not valid YAML" in err


@pytest.mark.parametrize("text", [
    SWEEP.replace("seeds: [1]", "seeds: [[" + ", ".join(["1"] * 50_000) + "]]"),
    SWEEP + "resources:\n  cpus: " + "x" * 100_000 + "\n",
    SWEEP + "grid:\n  " + "k" * 100_000 + ": []\n",
    SWEEP + "max_retries: -1" + "0" * 400 + "\n",
    SWEEP + "budget:\n  steps: 1" + "0" * 400 + "\n",
])
def test_a_sweep_error_quoting_a_long_value_is_short(tmp_path, text):
    from alda.sweep.spec import load_sweep

    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    with pytest.raises(AldaError) as err:
        load_sweep(path)
    assert len(str(err.value)) < 300, str(err.value)[:400]


# --------------------------------------------------------- 2. empty and folder configs


@pytest.mark.parametrize("text", ["", "\n\n", "# nothing here yet\n# train: {steps: 5}\n"])
def test_an_empty_config_file_is_refused_not_run_on_the_defaults(tmp_path, capsys, text):
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    assert main(["train", "--config", str(path), "--out", str(tmp_path / "run")]) == 2
    err = one_error_line(capsys)
    assert f"config {path} is empty (or only comments)" in err
    assert not (tmp_path / "run").exists()


def test_an_empty_config_option_is_refused(tmp_path, capsys):
    assert main(["train", "--config", "", "--out", str(tmp_path / "run")]) == 2
    assert "--config is empty" in one_error_line(capsys)


def test_a_config_that_is_a_directory_is_named_as_one(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "configs"
    folder.mkdir()
    assert main(["train", "--config", str(folder), "--out", str(tmp_path / "run")]) == 2
    err = one_error_line(capsys)
    assert f"config {folder} is a directory; a config file (.yaml) is expected" in err
    assert "built-in presets: " in err and "cpu" in err and "not found" not in err
    (tmp_path / "x.yaml").mkdir()
    with pytest.raises(AldaError, match="x.yaml is a directory"):
        load_preset(str(tmp_path / "x.yaml"))
    with pytest.raises(AldaError, match="config file not found: .*built-in presets: .*cpu"):
        load_preset(str(tmp_path / "missing.yaml"))
    # A folder that happens to share a preset's name does not hide the preset.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cpu").mkdir()
    assert load_preset("cpu")["env"]["task"] == "cartpole-balance"


# ------------------------------------------------------ 3. sweep --check and the GPUs


def test_sweep_check_refuses_gpus_this_machine_does_not_have(tmp_path, capsys,
                                                            monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)  # a lie is_available wins
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP + "resources:\n  gpus: 1\n")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--check"]) == 2
    err = one_error_line(capsys)
    assert "no node can run one of this sweep's runs: each needs 1 CPUs and 1 GPUs" in err
    assert not out.exists()
    path.write_text(SWEEP + "resources:\n  gpus: 0\n")
    assert main(["sweep", str(path), "--out", str(out), "--check"]) == 0
    assert "1 runs, each 1 CPUs and 0 GPUs" in capsys.readouterr().out
    # With --address the cluster's nodes are checked once it is reached, as before.
    path.write_text(SWEEP + "resources:\n  gpus: 1\n")
    assert main(["sweep", str(path), "--out", str(out), "--check", "--address",
                 "auto"]) == 0
    assert "the nodes of auto are checked for them when it starts" in \
        capsys.readouterr().out


def test_sweep_check_runs_the_sweeps_other_checks_too(tmp_path, capsys):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--check",
                 "--refresh", "0"]) == 2
    assert "--refresh must be a number of seconds > 0" in one_error_line(capsys)
    (tmp_path / "file").write_text("x")
    assert main(["sweep", str(path), "--out", str(tmp_path / "file"), "--check"]) == 2
    assert "is a file, not a folder" in one_error_line(capsys)


# ----------------------------------------------------------------- 4. step ceilings


@pytest.mark.parametrize("override, key", [
    ("train.steps=1000000000000000", "train.steps"),
    ("train.eval_every=1000000000000", "train.eval_every"),
    ("train.checkpoint_every=10000000000", "train.checkpoint_every"),
    ("train.seed_steps=10000000000", "train.seed_steps"),
])
def test_a_step_count_beyond_a_billion_is_refused(tmp_path, capsys, override, key):
    assert main(["train", "--config", "cpu", "--out", str(tmp_path / "run"), override]) == 2
    err = one_error_line(capsys)
    assert f"{key} must be from " in err and " to 10**9 (1,000,000,000 " in err
    assert override.split("=")[1] in err and not (tmp_path / "run").exists()


def test_a_billion_steps_is_still_accepted_and_a_resume_cannot_pass_the_ceiling(tmp_path):
    from alda.run.loop import resume_config

    assert make_config("cpu", ["train.steps=1000000000"]).train.steps == 10**9
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(dump_yaml(to_dict(make_config("cpu"))))
    with pytest.raises(AldaError, match=r"train.steps must be from 1 to 10\*\*9"):
        resume_config(run, ["train.steps=1000000000000000"])


def test_a_sweeps_budget_beyond_a_billion_steps_is_refused(tmp_path):
    from alda.sweep.spec import load_sweep

    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP + "budget:\n  steps: 1000000000000000\n")
    with pytest.raises(AldaError, match=r"budget.steps must be a whole number of agent "
                                        r"steps from 1 to 10\*\*9, got 1000000000000000"):
        load_sweep(path)


# ------------------------------------------------------- 5. resume commands to paste


@pytest.mark.parametrize("name", ["my runs/walker (seed 1)", "it's", "a;b", "plain"])
def test_a_resume_command_gives_the_run_directory_back_to_a_shell(tmp_path, name):
    run = tmp_path / name
    words = shlex.split(resume_command(run, "train.steps=10"))
    assert words == ["alda", "train", "--resume", str(run), "train.steps=10"]


def _pasted(text: str) -> list[str]:
    """The words of the `alda train --resume ...` command at the end of a message."""
    return shlex.split(text[text.index("alda train --resume"):].splitlines()[0])


def test_printed_resume_commands_quote_the_run_directory(tmp_path, capsys):
    from alda.run.checkpoints import RunCheckpoints
    from alda.run.directory import in_use, prepare_run_dir

    run = tmp_path / "my runs" / "walker (seed 1)"
    run.mkdir(parents=True)
    (run / "train.csv").write_text("step\n")
    with pytest.raises(AldaError) as err:  # an existing run: `use --resume RUN`
        prepare_run_dir(run, force=False)
    words = _pasted(str(err.value).replace(" to continue it", "\n"))
    assert words[:4] == ["alda", "train", "--resume", str(run)]
    assert _pasted(in_use(run, {}))[:4] == ["alda", "train", "--resume", str(run)]
    # The command printed when a signal stops the run.
    cfg = SimpleNamespace(train=SimpleNamespace(keep_checkpoints=2))
    checkpoints = RunCheckpoints(cfg, run, parts=None)
    checkpoints.save = lambda: run / "checkpoints" / "step_000000007.pt"
    assert checkpoints.stop() == run / "checkpoints" / "step_000000007.pt"
    out = capsys.readouterr().out
    assert _pasted(out) == ["alda", "train", "--resume", str(run)]

