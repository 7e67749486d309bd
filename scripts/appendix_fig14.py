"""Reproduce the paper's Fig. 14: squared errors of the attitude models (23) and (24).

    python scripts/appendix_fig14.py --out fig14.png [--preset hummingbird] [--half-width 0.05]

Prints the errors at t = 0.5 (model 24: zero to round-off; model 23: (15 * 15)^2 each)
and the largest error of each model over the window.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from climb_env.config.presets import load_quadrotor_params  # noqa: E402
from climb_env.flight.dynamics import appendix_validation_errors  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="output image (.png)")
    ap.add_argument("--preset", default="hummingbird", help="quadrotor preset in configs/quadrotors")
    ap.add_argument("--half-width", type=float, default=0.05, help="plot t in 0.5 +- this (s)")
    args = ap.parse_args(argv)
    if not args.half_width > 0:
        raise SystemExit("--half-width must be positive")
    params = load_quadrotor_params(args.preset)
    t = np.linspace(0.5 - args.half_width, 0.5 + args.half_width, 2001)
    err = appendix_validation_errors(t, params)
    at_half = appendix_validation_errors(np.array([0.5]), params)

    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for ax, name, sym in zip(axes, ("psi", "theta", "phi"), ("\\psi", "\\theta", "\\phi")):
        ax.plot(t, err[f"E_{name}_b"], label=f"$E_{{{sym}}}^b$ (model 23)", color="tab:red")
        ax.plot(t, err[f"E_{name}_c"], label=f"$E_{{{sym}}}^c$ (model 24)", color="tab:blue")
        ax.axvline(0.5, color="0.7", lw=0.8, ls=":")
        ax.set_ylabel("squared error (rad/s$^2$)$^2$")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. 14: errors of the approximate attitude models ({params.name})")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    for key in sorted(err):
        print(f"{key:>10}: at t=0.5 {at_half[key][0]:.6g}, max over window {err[key].max():.6g}")
    print(f"(15 * 15)^2 = {(15 * 15) ** 2}; figure written to {args.out}")


if __name__ == "__main__":
    main()
