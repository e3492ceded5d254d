"""docs/img/patch_tower.png: a tower of ten e = 8 cubes (a = 5 mm, E = 10 MPa, restitution
0.3, mu = 0.5; each about 1 mrad and 0.1 mm off, as tests/test_patch.py's _stack) on a floor,
the largest |omega| of its cubes against time with the point and the patch contact models
(and, printed, the largest in 0.9-1 s and after, and the largest tilts)
(docs/validation.md, "Flat faces: the patch model").

    python docs/scripts/patch_tower.py [--duration 1.5]   (needs pytest: the tower is the tests')
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.test_patch import _stack, _tilts  # noqa: E402  (the tower the tests build, its tilts)


def run(model: str, duration: float, every: int = 200) -> np.ndarray:
    sim = _stack(model, 10)
    rows = []
    for _ in range(int(round(duration / sim.dt / every))):
        sim.run(every)
        w = sim.state()["angular_velocities"]
        rows.append((sim.time, np.linalg.norm(w, axis=1).max(), _tilts(sim).max()))
    return np.array(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.5)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "img" / "patch_tower.png"))
    args = parser.parse_args()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for model, style in (("point", "C3-"), ("patch", "C0-")):
        rows = run(model, args.duration)
        ax.semilogy(rows[:, 0], np.maximum(rows[:, 1], 1e-16), style, lw=0.8, label=f"{model} model")
        for lo, hi in ((0.9, 1.0), (1.0, args.duration)):
            part = rows[(rows[:, 0] > lo) & (rows[:, 0] <= hi)]
            print(f"{model}: max |omega| {lo}-{hi} s: {part[:, 1].max():.3e} rad/s, tilt {part[:, 2].max():.2e} rad")
        half = rows[:, 0] <= 0.5
        print(f"{model}: largest tilt to 0.5 s {rows[half, 2].max():.2e} rad, after {rows[~half, 2].max():.2e} rad")
    ax.axhline(1e-3, color="0.5", ls=":", lw=1, label="the issue's 1e-3 rad/s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("largest |omega| of the ten cubes (rad/s)")
    ax.set_title("tower of ten e = 8 cubes on a floor (mu = 0.5)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
