"""Run examples/liggghts' decks in LIGGGHTS and in sqdem, one after the other on one core,
and compare them (docs/liggghts.md, "Examples, and the same decks in LIGGGHTS").

    python benchmarks/liggghts/compare_decks.py [--lmp PATH] [NAME ...]   (default: all four)

Works in runs/decks/ (git-ignored): copies the decks there and the hopper's mesh to
runs/meshes/, runs `lmp -in in.NAME` and `sqdem run in.NAME` (NUMBA_NUM_THREADS=1), and
prints per deck the wall times, `uptime` before and after, and the last frames of the
`dump custom` files both write: particle counts and, by id, the largest difference of
each column the two share.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DECKS = {"collision": "collision.liggghts", "wall_impact": "wall60000.liggghts", "cylinder_fill": "fill25000.liggghts",
         "hopper": "hopper20000.liggghts"}  # fmt: skip


def last_frame(path: Path) -> tuple[int, list[str], np.ndarray]:
    """(step, columns, rows sorted by id) of a LAMMPS text dump's last frame."""
    lines = path.read_text().split("ITEM: TIMESTEP\n")[-1].splitlines()
    columns = lines[7].split()[2:]
    rows = np.array([[float(v) for v in row.split()] for row in lines[8:]]).reshape(-1, len(columns))
    return int(lines[0]), columns, rows[np.argsort(rows[:, 0])] if len(rows) else rows


def timed(command: list[str], cwd: Path, env=None) -> float:
    start = time.perf_counter()
    subprocess.run(command, cwd=cwd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", default=list(DECKS))
    parser.add_argument("--lmp", default=os.environ.get("LMP", "/opt/liggghts/src/lmp_auto"))
    args = parser.parse_args()
    work = HERE / "runs" / "decks"
    (work / "post").mkdir(parents=True, exist_ok=True)
    (work.parent / "meshes").mkdir(exist_ok=True)
    shutil.copy(ROOT / "examples" / "meshes" / "hopper.stl", work.parent / "meshes" / "hopper.stl")
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    print("load:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    for name in args.names:
        shutil.copy(ROOT / "examples" / "liggghts" / f"in.{name}", work / f"in.{name}")
        for old in (work / "post").glob("*"):
            old.unlink()
        t_lig = timed([args.lmp, "-in", f"in.{name}", "-log", f"log.{name}"], work)
        lig = last_frame(work / "post" / DECKS[name])
        out = work / f"sqdem_{name}"
        t_sq = timed(["sqdem", "run", f"in.{name}", "--out", str(out), "--quiet"], work, env)
        sq = last_frame(out / "post" / DECKS[name])
        shared = [c for c in lig[1] if c in sq[1] and c not in ("id", "type")]
        diffs = ""
        if len(lig[2]) == len(sq[2]) and len(lig[2]) and np.array_equal(lig[2][:, 0], sq[2][:, 0]):
            diffs = ", ".join(f"{c} {np.abs(lig[2][:, lig[1].index(c)] - sq[2][:, sq[1].index(c)]).max():.2g}"
                              for c in shared)  # fmt: skip
        print(f"{name}: LIGGGHTS {t_lig:.2f} s, sqdem {t_sq:.2f} s; last frame step {lig[0]} / {sq[0]}, particles "
              f"{len(lig[2])} / {len(sq[2])}" + (f"; largest differences by id: {diffs}" if diffs else ""))
    print("load:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
