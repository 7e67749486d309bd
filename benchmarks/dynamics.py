"""Drone-substeps per second of the fused kernel (controller + one RK4 step per substep).

    python benchmarks/dynamics.py [--substeps 10] [--repeats 15]

Compares ``cascade.simulate`` (numba; prange over chunks from PARALLEL_MIN_DRONES drones) with
the numpy reference run as a plain per-drone Python loop (``flight.reference.simulate`` on one drone
at a time) and batched over K. Targets: >= 2e6 drone-substeps/s at K = 5 (10 substeps per
call), >= 5e6 at K = 5120. Prints medians and ratios. The per-drone loop at K = 5120 is timed on
a subset of drones and scaled (its cost is linear in K).
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from climb_env.flight import reference
from climb_env.flight.cascade import (
    LEVEL_POSITION, PARALLEL_MIN_DRONES, CascadeGains, advance_range, simulate,
)
from climb_env.flight.dynamics import QuadrotorParams, hover_state

DT = 0.002


def setup(K: int, params: QuadrotorParams, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    state = hover_state(rng.uniform(-50, 50, (K, 3)) + [0, 0, 20], rng.uniform(-3, 3, K), params)
    command = np.c_[state[:, :3] + rng.normal(size=(K, 3)), np.zeros((K, 3)), rng.uniform(-3, 3, K)]
    return state, np.zeros((K, 3)), command


def median_time(fn, repeats: int, clock=time.perf_counter) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--substeps", type=int, default=10, help="physics substeps per call")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args(argv)
    params, gains, n = QuadrotorParams(), CascadeGains(), args.substeps
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"numba threads: {numba.get_num_threads()} on {os.cpu_count()} CPUs (load average {load:.2f}), "
          f"dt = {DT} s, {n} substeps per call")
    header = f"{'K':>6} {'variant':<26} {'median / call':>14} {'drone-substeps/s':>17} {'vs kernel':>10}"
    print(header)
    print("-" * len(header))
    for K, target in ((5, 2e6), (5120, 5e6)):
        state, integ, cmd = setup(K, params)
        simulate(state, integ, cmd, LEVEL_POSITION, params, gains, DT, n)  # compile / load the cache
        reps = args.repeats * (200 if K < 100 else 1)
        t_kernel = median_time(lambda: simulate(state, integ, cmd, LEVEL_POSITION, params, gains, DT, n), reps)

        sub = min(K, 20)  # the per-drone loop is linear in K: time `sub` drones, scale up
        rows = [(state[k:k + 1].copy(), integ[k:k + 1].copy(), cmd[k:k + 1].copy()) for k in range(sub)]

        def per_drone() -> None:
            for s, i, c in rows:
                reference.simulate(s, i, c, LEVEL_POSITION, params, gains, DT, n)

        t_loop = median_time(per_drone, max(3, args.repeats // 3)) * K / sub
        sb, ib, cb = state.copy(), integ.copy(), cmd.copy()
        t_batch = median_time(lambda: reference.simulate(sb, ib, cb, LEVEL_POSITION, params, gains, DT, n),
                              max(3, args.repeats // 3))
        for name, t in (("numba kernel", t_kernel), ("numpy batched over K", t_batch),
                        ("python loop per drone" + (" (scaled)" if sub < K else ""), t_loop)):
            rate = K * n / t
            print(f"{K:>6} {name:<26} {t * 1e6:>11.1f} us {rate:>17.3e} {t / t_kernel:>9.1f}x")
        rate = K * n / t_kernel
        verdict = "meets" if rate >= target else "MISSES"
        print(f"{'':>6} kernel {verdict} the target {target:.0e}/s ({rate / target:.2f}x); "
              f"{t_kernel / n * 1e6:.2f} us per substep for {K} drones")
        # The calling thread's CPU time of the serial kernel is nearly immune to other load;
        # the drones are independent, so cores x that rate is what an idle machine gives.
        serial = median_time(lambda: advance_range(state, integ, cmd, LEVEL_POSITION, params.pack(), gains.pack(),
                                                    DT, n, 0, K), max(3, reps // 4), clock=time.thread_time)
        cores = 1 if K < PARALLEL_MIN_DRONES else min(numba.get_num_threads(), os.cpu_count() or 1)
        print(f"{'':>6} serial kernel thread CPU time {serial / (K * n) * 1e9:.0f} ns per drone-substep -> "
              f"{cores * K * n / serial:.3e}/s on {cores} idle core(s)")
    print("(Wall-time medians move with other load on the machine; rerun on an idle one.)")


if __name__ == "__main__":
    main()
