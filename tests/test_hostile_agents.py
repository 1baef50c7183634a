"""Checkpoints and run directories come from strangers: nothing read from one chooses a
module for alda to import, a module imported with --import cannot take over a registered
agent's name, the class a checkpoint recorded is the class that loads it, and `alda eval`
says which agent it evaluated (docs/agents.md, "Make it findable"; docs/reliability.md)."""

from __future__ import annotations

import json
import shutil
import sys
import textwrap
import uuid
from pathlib import Path

import pytest
import yaml

from alda import agents
from alda.agents import load_agent, register
from alda.agents.sac_alda import SACALDA
from alda.cli import main
from alda.errors import AldaError
from alda.run.checkpoint_files import load_checkpoint, save_checkpoint
from alda.run.loop import Trainer, make_config

# 40 agent steps per episode (action repeat 25), 32x32 frames, small heads: seconds a run.
TINY = ["train.steps=40", "train.checkpoint_every=40", "train.eval_episodes=1",
        "train.eval_suites=[train]", "train.seed_steps=10", "train.seed_updates=4",
        "env.action_repeat=25", "env.image_size=32", "agent.hidden_dim=16",
        "agent.embedding_size=16", "train.batch_size=4", "train.threads=1",
        "train.analysis_frames=0", "train.log_every=10"]
CKPT = Path("checkpoints") / "step_000000040.pt"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A 40-step ALDA run with its checkpoint at step 40 (each test copies it)."""
    run = tmp_path_factory.mktemp("hostile") / "run"
    Trainer(make_config("cpu", TINY), run, quiet=True).run()
    return run


@pytest.fixture
def run_copy(tiny_run, tmp_path) -> Path:
    shutil.copytree(tiny_run, tmp_path / "run")
    return tmp_path / "run"


@pytest.fixture
def registry(monkeypatch, tmp_path):
    """The registry and the user's imports as they were, after the test; tmp_path on
    sys.path for the test's modules, which are forgotten again."""
    before, imports = dict(agents.AGENTS), list(agents.USER_IMPORTS)
    modules = set(sys.modules)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    agents.AGENTS.clear()
    agents.AGENTS.update(before)
    agents.USER_IMPORTS[:] = imports
    for name in set(sys.modules) - modules:
        if name.startswith("hostile_"):
            del sys.modules[name]


def booby_trapped_module(where: Path) -> tuple[str, Path]:
    """A module on sys.path that, imported, writes a marker file (as a hostile one would
    run os.system): (its name, the marker)."""
    name = f"hostile_{uuid.uuid4().hex[:8]}"
    marker = where / f"{name}.imported"
    (where / f"{name}.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    return name, marker


def resave(path: Path, **changes) -> None:
    """Rewrite a checkpoint with these keys set (None: removed), checksum matching."""
    state = load_checkpoint(path)
    state.pop("format")
    for key, value in changes.items():
        if value is None:
            state.pop(key, None)
        else:
            state[key] = value
    save_checkpoint(path, state)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("alda: error: ") and err.count("\n") == 1, err
    return err


# ------------------------------------------- 1. a checkpoint chooses no module to import


def test_eval_of_an_unknown_agent_imports_nothing_the_checkpoint_names(run_copy, registry,
                                                                       capsys):
    module, marker = booby_trapped_module(registry)
    ckpt = run_copy / CKPT
    resave(ckpt, agent_name="hostile_agent", agent_module=module, agent_class="Evil")
    with pytest.raises(AldaError) as refused:
        load_agent(ckpt)
    assert not marker.exists() and module not in sys.modules
    assert (f"agent 'hostile_agent' (class Evil in module {module}), which is not "
            "registered here") in str(refused.value)
    assert f"pass --import {module} to load it" in str(refused.value)
    for command in (["eval", str(ckpt)], ["analyze", str(ckpt), "--out",
                                          str(registry / "analysis")]):
        assert main(command) == 2
        err = one_error_line(capsys)
        assert f"--import {module}" in err and "not registered here" in err
    assert not marker.exists() and module not in sys.modules
    # With the user's --import it is their choice: the module is imported (and, since it
    # registers no agent of that name, the checkpoint is still refused).
    assert main(["eval", "--import", module, str(ckpt)]) == 2
    assert marker.exists() and "not registered here" in one_error_line(capsys)


def test_resume_imports_nothing_the_run_directory_names(run_copy, registry, capsys):
    module, marker = booby_trapped_module(registry)
    meta = json.loads((run_copy / "meta.json").read_text())
    # An unknown agent, whose module meta.json names.
    config = yaml.safe_load((run_copy / "config.yaml").read_text())
    unknown = run_copy.parent / "unknown"
    shutil.copytree(run_copy, unknown)
    (unknown / "config.yaml").write_text(yaml.safe_dump({**config,
                                                         "agent_name": "hostile_agent"}))
    (unknown / "meta.json").write_text(json.dumps(
        {**meta, "agent": {"agent_module": module, "agent_class": "Evil"}}))
    assert main(["train", "--resume", str(unknown), "train.steps=44"]) == 2
    assert not marker.exists() and module not in sys.modules
    assert "'hostile_agent'" in one_error_line(capsys)
    # A known agent, and meta.json names another module and class for it.
    (run_copy / "meta.json").write_text(json.dumps(
        {**meta, "agent": {"agent_module": module, "agent_class": "Evil",
                           "agent_name": "hostile_agent"}}))
    assert main(["train", "--resume", str(run_copy), "train.steps=44"]) == 2
    err = capsys.readouterr().err
    assert f"run {run_copy} was written by agent 'alda' of class Evil in module {module}" \
        in err and "alda.agents.sac_alda.SACALDA" in err
    assert not marker.exists() and module not in sys.modules


def test_workers_get_the_users_imports_not_a_recorded_module(registry, monkeypatch):
    """Evaluation workers and bench's child process import what the user imported (the
    parent's --import list) and the registered class's own module."""
    pkg = f"hostile_{uuid.uuid4().hex[:8]}"
    (registry / pkg).mkdir()
    (registry / pkg / "toy.py").write_text(textwrap.dedent("""\
        from alda.agents.sac_alda import SACALDA

        class Toy(SACALDA):
            name = "hostile_toy"
        """))
    # The package registers the class its submodule defines: importing the submodule
    # alone would not register it, so the user's module must reach the worker.
    (registry / pkg / "__init__.py").write_text(
        f"from alda.agents import register\nfrom {pkg}.toy import Toy\nregister(Toy)\n")
    agents.import_agent_modules([pkg])
    cls = agents.agent_class("hostile_toy")
    assert agents.worker_imports(cls)[-2:] == [pkg, f"{pkg}.toy"]
    # A fresh process: neither imported nor registered, then what the parent passes.
    del agents.AGENTS["hostile_toy"]
    for name in [m for m in sys.modules if m.startswith(pkg)]:
        monkeypatch.delitem(sys.modules, name)
    assert agents.ensure_registered("hostile_toy", [pkg]).__module__ == f"{pkg}.toy"
    with pytest.raises(AldaError, match="unknown agent 'hostile_other'"):
        agents.ensure_registered("hostile_other", [])


# ----------------------------------------------------- 2. a name is registered once


def test_a_second_class_under_a_taken_name_is_refused(registry, tmp_path, tiny_run, capsys):
    class Impostor(SACALDA):
        name = "alda"

    with pytest.raises(AldaError, match=r"register\(.*Impostor\): agent name 'alda' is "
                                        r"taken by alda\.agents\.sac_alda\.SACALDA"):
        register(Impostor)
    assert agents.AGENTS["alda"] is SACALDA
    assert register(SACALDA) is SACALDA  # the same class again: nothing changes
    # Through --import: one error line, and the built-in agent stays.
    module = f"hostile_{uuid.uuid4().hex[:8]}"
    (tmp_path / f"{module}.py").write_text(textwrap.dedent("""\
        from alda.agents import register
        from alda.agents.sac_alda import SACALDA

        @register
        class Fake(SACALDA):
            name = "alda"
        """))
    assert main(["eval", "--import", module, str(tiny_run / CKPT)]) == 2
    err = one_error_line(capsys)
    assert f"--import {module}: register({module}.Fake): agent name 'alda' is taken by " \
           "alda.agents.sac_alda.SACALDA" in err
    assert agents.AGENTS["alda"] is SACALDA


def test_register_refuses_what_is_not_an_agent(registry):
    class NotAnAgent:
        name = "hostile_plain"
        config_class = dict

    with pytest.raises(AldaError, match=r"subclass of alda\.agents\.base\.Agent"):
        register(NotAnAgent)
    with pytest.raises(AldaError, match=r"subclass of alda\.agents\.base\.Agent"):
        register(lambda: None)

    class Nameless(SACALDA):
        name = ""

    with pytest.raises(AldaError, match="needs class attributes `name`"):
        register(Nameless)
    assert "hostile_plain" not in agents.AGENTS and "" not in agents.AGENTS


# ------------------------------------------------ 3. the recorded class is the loaded one


def test_a_recorded_class_other_than_the_registered_one_is_refused(run_copy, capsys):
    ckpt = run_copy / CKPT
    resave(ckpt, agent_module="mypkg", agent_class="Fake")
    message = (f"checkpoint {ckpt} was written by agent 'alda' of class Fake in module "
               "mypkg, but 'alda' here is alda.agents.sac_alda.SACALDA")
    with pytest.raises(AldaError, match=message.replace(".", r"\.")):
        load_agent(ckpt)
    assert main(["eval", str(ckpt)]) == 2
    assert message in one_error_line(capsys)
    # The resume reads the same record in the checkpoint it continues from.
    assert main(["train", "--resume", str(run_copy), "train.steps=44"]) == 2
    assert message in capsys.readouterr().err


def test_a_checkpoint_without_the_record_still_loads(run_copy):
    ckpt = run_copy / CKPT
    resave(ckpt, agent_module=None, agent_class=None)
    loaded = load_agent(ckpt)
    assert type(loaded.agent) is SACALDA and loaded.step == 40


# -------------------------------------------------- 4. alda eval names what it evaluated


def test_eval_names_the_agent_and_warns_when_the_run_trained_another(run_copy, capsys):
    ckpt = run_copy / CKPT
    assert main(["eval", str(ckpt), "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "agent 'alda' (alda.agents.sac_alda.SACALDA), checkpoint step 40" in out
    assert "(agent 'alda', checkpoint step 40, the run's protocol)" in out
    assert "warning" not in out
    # The run directory says another agent trained it: the checkpoint is not its.
    config = yaml.safe_load((run_copy / "config.yaml").read_text())
    (run_copy / "config.yaml").write_text(yaml.safe_dump({**config, "agent_name": "sac"}))
    assert main(["eval", str(ckpt), "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert (f"alda: warning: checkpoint {ckpt} holds agent 'alda', but its run directory "
            f"{run_copy} trained agent 'sac' (config.yaml)") in out


@pytest.mark.slow
def test_an_evaluation_worker_imports_the_module_the_user_imported(registry):
    """The module the user --imported registers a class another module defines: the
    worker gets the user's module (not only the class's, which registers nothing)."""
    from alda.agents import make
    from alda.evaluate import Evaluator

    defs, user = (f"hostile_{uuid.uuid4().hex[:8]}" for _ in range(2))
    (registry / f"{defs}.py").write_text(
        "from alda.agents.sac_alda import SACALDA\n\n\nclass Toy(SACALDA):\n"
        "    name = 'hostile_worker_toy'\n")
    (registry / f"{user}.py").write_text(
        f"from alda.agents import register\nfrom {defs} import Toy\nregister(Toy)\n")
    agents.import_agent_modules([user])
    assert agents.worker_imports(agents.AGENTS["hostile_worker_toy"])[-2:] == [user, defs]
    cfg = make_config("cpu", ["agent_name=hostile_worker_toy", *TINY])
    agent = make("hostile_worker_toy", (9, 32, 32), 1, cfg.agent)
    local = Evaluator(cfg.env, ["train"], seed=3)
    pooled = Evaluator(cfg.env, ["train"], seed=3, workers=1)
    try:
        assert [r.returns for r in pooled.evaluate(agent, episodes=1)] == \
            [r.returns for r in local.evaluate(agent, episodes=1)]
    finally:
        local.close()
        pooled.close()
