import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"


@pytest.fixture
def granpde_cli(tmp_path):
    """Run ``python -m granpde ARGS`` in a subprocess; returns CompletedProcess."""
    import subprocess

    def run(*args, cwd=tmp_path, timeout=600):
        return subprocess.run(
            [sys.executable, "-m", "granpde", *map(str, args)],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**os.environ, "PYTHONWARNINGS": "ignore"},
        )

    return run
