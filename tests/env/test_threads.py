"""Importing climb_env makes idle OpenMP threads sleep, keeps a user's own settings, and can be opted out of."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from climb_env import threads

ROOT = Path(__file__).resolve().parents[2]
PROBE = "import json, os, climb_env; print(json.dumps({k: os.environ.get(k) for k in ('OMP_WAIT_POLICY', 'KMP_BLOCKTIME')}))"


def fresh_import(**env: str) -> dict:
    """The thread variables a new interpreter sees after `import climb_env`, from `env` only."""
    base = {k: v for k, v in os.environ.items()
            if k not in threads.IDLE_THREADS_SLEEP and k != threads.OPT_OUT_VARIABLE}
    base["PYTHONPATH"] = str(ROOT)
    out = subprocess.run([sys.executable, "-c", PROBE], env={**base, **env}, check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out)


def test_import_sets_idle_threads_to_sleep() -> None:
    assert fresh_import() == threads.IDLE_THREADS_SLEEP


def test_a_users_own_setting_is_kept() -> None:
    assert fresh_import(OMP_WAIT_POLICY="ACTIVE")["OMP_WAIT_POLICY"] == "ACTIVE"


@pytest.mark.parametrize("value", ["keep", "KEEP", " keep "])
def test_opt_out_leaves_the_environment_alone(value: str) -> None:
    assert fresh_import(CLIMB_ENV_THREADS=value) == {"OMP_WAIT_POLICY": None, "KMP_BLOCKTIME": None}


def test_arrange_reports_only_what_it_set(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(threads.OPT_OUT_VARIABLE, raising=False)
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    monkeypatch.delenv("KMP_BLOCKTIME", raising=False)
    assert threads.arrange() == {"KMP_BLOCKTIME": "0"}
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"
