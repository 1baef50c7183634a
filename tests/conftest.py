"""README's test command runs the quick tests in two pytest-xdist workers, one per core of
the 2-core machine. Each worker takes one torch thread: two processes with a thread per
core each wait on each other's core (docs/benchmarks.md, "Threads under load").

`load_script` gives the tests of scripts/ their script as a module."""

import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    import torch

    torch.set_num_threads(1)

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture(scope="session")
def load_script() -> Callable[[str], ModuleType]:
    """scripts/NAME.py executed as the module NAME (scripts/ is not a package): a fresh
    module on every call, registered in sys.modules as it runs, as an import would."""

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module

    return load
