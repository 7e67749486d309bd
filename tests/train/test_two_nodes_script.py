"""scripts/ray_two_nodes.py stops what it started and only that: the processes naming its marks and their
children, whatever signal it takes; the addresses it calls loopback are loopback."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("ray_two_nodes", ROOT / "scripts" / "ray_two_nodes.py")
two_nodes = importlib.util.module_from_spec(spec)
spec.loader.exec_module(two_nodes)

pytestmark = pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="reads /proc (Linux)")


def _spawn(code: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code, *args])


def _wait_until(predicate, seconds: float = 20.0) -> None:
    deadline = time.monotonic() + seconds
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.1)


def test_stop_nodes_ends_the_marked_processes_and_their_children_only(tmp_path: Path) -> None:
    mark = str(tmp_path / "marked")
    # A marked parent whose child does not name the mark (as Ray's agents rename themselves); one that
    # ignores SIGTERM; and a bystander that must survive.
    parent = _spawn("import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', 'import time; "
                    "time.sleep(120)']); time.sleep(120)", mark)
    stubborn = _spawn("import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(120)", mark)
    bystander = _spawn("import time; time.sleep(120)", str(tmp_path / "other"))
    try:
        _wait_until(lambda: len(two_nodes.node_processes((mark,))) == 3)
        found = two_nodes.node_processes((mark,))
        assert {parent.pid, stubborn.pid} < found and bystander.pid not in found and len(found) == 3
        two_nodes.STOP_GRACE_S = 3.0
        assert two_nodes.stop_nodes((mark,)) == 3
        assert two_nodes.node_processes((mark,)) == set()
        assert parent.wait(10) is not None and stubborn.wait(10) is not None
        assert bystander.poll() is None
    finally:
        for proc in (parent, stubborn, bystander):
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("ip, loopback", [("127.0.0.1", True), ("::1", True), ("::ffff:127.0.0.1", True),
                                          ("*", False), ("0.0.0.0", False), ("192.0.2.2", False)])
def test_loopback_addresses(ip: str, loopback: bool) -> None:
    assert two_nodes.is_loopback(ip) is loopback
