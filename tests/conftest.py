import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def np_rng():
    return np.random.default_rng(12345)


def run_cli(*args, cwd=None, timeout=600, env=None):
    """Run the real `gmapd` console entry point in a subprocess."""
    e = dict(os.environ)
    if env:
        e.update(env)
    return subprocess.run([sys.executable, "-c", "import sys; from benchmarks.app.cli import main; sys.exit(main())", *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout, env=e)


@pytest.fixture
def cli():
    return run_cli
