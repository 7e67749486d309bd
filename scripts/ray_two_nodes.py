"""A two-node Ray run on one machine: what a user does on real machines, on loopback addresses.

Run: `PYTHONPATH=$PWD .venv/bin/python scripts/ray_two_nodes.py --out runs/two_nodes [--agent-steps 20000]`.

1. `ray start --head` and `ray start --address=...` as two processes on 127.0.0.1, one CPU each,
   in a temporary Ray directory of their own (a Ray the user runs elsewhere is not touched);
2. prints the addresses the two nodes listen on (`ss -ltnp`): the cluster's address and the nodes'
   IPs are loopback ones, but Ray 2.61 on Linux also binds some servers to every interface;
3. `climb-train --set rllib.ray_address=127.0.0.1:PORT` with two env runners of one CPU each, so
   that Ray can place them only one per node; where they ran is read back from the cluster's actor
   table (the node of each `SingleAgentEnvRunner`) and must be both nodes;
4. `climb-eval --policy OUT/train/checkpoint/policy.pt` on one episode;
5. stops both nodes, also when a step fails or on Ctrl-C: every process whose command line names the
   temporary directory or the cluster's port, and their children (never `ray stop`, which stops
   every Ray on the machine).

Exit status 0 when every step passed; the output says what each found.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
RAY = str(Path(sys.executable).with_name("ray"))
LOOPBACK = "127.0.0.1"
RUNNER_CLASS = "SingleAgentEnvRunner"
STOP_GRACE_S = 15.0
START_TIMEOUT_S = 120.0


class StepFailed(RuntimeError):
    """One step of the run did not do what it should; the message says which and why."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def run(cmd: list[str], what: str, timeout: float) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    print(f"$ {' '.join(cmd)}", flush=True)
    try:
        done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise StepFailed(f"{what}: no answer within {timeout:.0f} s") from None
    if done.returncode:
        raise StepFailed(f"{what} failed (exit {done.returncode}):\n{done.stderr[-2000:]}")
    return done.stdout


def node_processes(marks: tuple[str, ...]) -> set[int]:
    """Pids whose command line contains one of `marks`, and their descendants (Linux /proc)."""
    pids, parents = set(), {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace") + " "
            parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if any(mark in cmdline for mark in marks):
            pids.add(int(entry.name))
    grown = True
    while grown:
        children = {pid for pid, parent in parents.items() if parent in pids} - pids
        pids |= children
        grown = bool(children)
    return pids


def stop_nodes(marks: tuple[str, ...]) -> int:
    """SIGTERM, then after STOP_GRACE_S SIGKILL, the nodes' processes; returns how many were running."""
    pids = node_processes(marks)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        while node_processes(marks) and time.monotonic() < deadline:
            time.sleep(0.5)
        if not node_processes(marks):
            break
    return len(pids)


def listening_addresses(pids: set[int]) -> set[str]:
    """The local addresses the processes `pids` listen on (TCP), from `ss -ltnp`."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    found = set()
    for line in out.splitlines():
        owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
        if owners & pids:
            local = line.split()[3]
            found.add(local.rsplit(":", 1)[0].strip("[]"))
    return found


def is_loopback(ip: str) -> bool:
    if ip == "*":
        return False
    address = ipaddress.ip_address(ip.split("%")[0])
    return (getattr(address, "ipv4_mapped", None) or address).is_loopback


def runner_nodes(address: str) -> tuple[set[str], set[str]]:
    """(nodes of the cluster, nodes the env runners of the last job ran on), from the cluster's tables.

    The actor table is Ray's debugging API (`ray._private.state.actors`): the public state API
    (`ray.util.state`) needs the dashboard, which the nodes are started without."""
    import ray
    from ray._private import state

    ray.init(address=address, log_to_driver=False)
    try:
        nodes = {node["NodeID"] for node in ray.nodes()}
        actors = [a for a in state.actors().values() if a.get("ActorClassName", "").endswith(RUNNER_CLASS)]
        last_job = max((a["JobID"] for a in actors), default=None)
        placed = {a["Address"]["NodeID"] for a in actors if a["JobID"] == last_job}
    finally:
        ray.shutdown()
    return nodes, placed


def two_node_run(out: Path, agent_steps: int, timeout: float) -> None:
    port, client_port = free_port(), free_port()
    address = f"{LOOPBACK}:{port}"
    temp_dir = Path(tempfile.mkdtemp(prefix="c2n_", dir="/tmp"))  # short: Ray's socket paths are length-capped
    # The port in any address form: Ray swaps a loopback node IP for the host's in some command lines.
    marks = (str(temp_dir), f":{port} ", f"--gcs-address={address}")
    common = ["--node-ip-address", LOOPBACK, "--num-cpus", "1", "--disable-usage-stats"]
    try:
        run([RAY, "start", "--head", "--port", str(port), "--temp-dir", str(temp_dir), "--include-dashboard=false",
             "--ray-client-server-port", str(client_port), *common], "ray start --head", START_TIMEOUT_S)
        run([RAY, "start", "--address", address, *common], "ray start (second node)", START_TIMEOUT_S)
        listening = listening_addresses(node_processes(marks))
        beyond = sorted(ip for ip in listening if not is_loopback(ip))
        # Ray (2.61, Linux) binds some servers to every interface whatever --node-ip-address says; its
        # loopback-only mode (RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0) refuses a second node. Said, not hidden.
        print(f"the nodes listen on: {sorted(listening)}" + (f" (beyond loopback: {beyond})" if beyond else ""))
        train_dir = out / "train"
        stdout = run([PYTHON, "-m", "train.cli", "--config", str(ROOT / "configs" / "train" / "rllib_ppo.yaml"),
                      "--out", str(train_dir),
                      "--set", f"rllib.ray_address={address}", "--set", "rllib.num_env_runners=2",
                      "--set", "rllib.envs_per_env_runner=8", "--set", "rllib.train_batch_size=400",
                      "--set", "rllib.minibatch_size=200", "--set", f"total_timesteps={agent_steps}",
                      "--set", "env_overrides.episode_seconds=4.0", "--set", "env_overrides.wall_pool_size=4"],
                     "climb-train on the two nodes", timeout)
        print(stdout.strip())
        nodes, placed = runner_nodes(address)
        print(f"cluster nodes: {len(nodes)}; the env runners ran on {len(placed & nodes)} of them")
        if len(nodes) != 2 or placed != nodes:
            raise StepFailed(f"the env runners ran on {sorted(placed)}, not on both nodes {sorted(nodes)}")
        policy = train_dir / "checkpoint" / "policy.pt"
        stdout = run([PYTHON, "-m", "evaluation.cli", "--policy", str(policy), "--config", "paper",
                      "--episodes", "1", "--seed", "0", "--out", str(out / "eval"),
                      "--set", "episode_seconds=2.0", "--set", "wall_pool_size=4"], "climb-eval", timeout)
        print(stdout.strip().splitlines()[-1] if stdout.strip() else "climb-eval: done")
    finally:
        stopped = stop_nodes(marks)
        left = node_processes(marks)
        shutil.rmtree(temp_dir, ignore_errors=True)
        print(f"stopped the two nodes ({stopped} processes)" + (f"; still running: {sorted(left)}" if left else ""))
        if left:
            raise StepFailed(f"node processes still running after SIGKILL: {sorted(left)}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True,
                   help="a new folder for the run (train/) and its evaluation (eval/)")
    p.add_argument("--agent-steps", type=int, default=20_000)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds allowed for each step")
    args = p.parse_args(argv)
    if args.out.exists():
        p.error(f"--out {args.out} exists: give a new folder (the run and its evaluation go inside)")
    try:
        two_node_run(args.out, args.agent_steps, args.timeout)
    except StepFailed as exc:
        print(f"ray_two_nodes: error: {exc}", file=sys.stderr)
        return 1
    print("ray_two_nodes: passed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
