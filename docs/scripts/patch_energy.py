"""Random near-face elastic collisions of two e = 8 cubes (docs/validation.md, "Random
near-face collisions"; tests/test_patch.py's _near_face_collision): both cubes tilted 0-2.5
degrees about random axes, the upper one offset up to 0.4 a sideways, both spinning (up to
about 1 rad/s), meeting at 0.4 m/s, frictionless and elastic, no gravity. Prints, for each
trial and model, the relative change of the kinetic energy across the collision, to the
first parting (energy is all kinetic before and after), and the median and largest over
the trials.

    python docs/scripts/patch_energy.py [--trials 12] [--seed 0] [--dt 2.5e-7] [--model point patch]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from sqdem.contact.patch import MODEL_PATCH, MODEL_POINT  # noqa: E402
from tests.test_patch import _near_face_collision  # noqa: E402  (the collision the tests run)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dt", type=float, default=2.5e-7)
    parser.add_argument("--model", nargs="+", default=["point", "patch"])
    args = parser.parse_args()
    for model in args.model:
        rng = np.random.default_rng(args.seed)  # the same trials for every model
        changes = []
        for k in range(args.trials):
            change, apart, switches, models = _near_face_collision(model, args.dt, rng)
            held = "/".join({MODEL_POINT: "point", MODEL_PATCH: "patch"}.get(m, str(m)) for m in sorted(models))
            note = ("" if apart else " (still in contact)") + (f" ({switches} model switches)" if switches else "")
            note += f" [{held}]" if model == "patch" else ""
            print(f"{model} trial {k}: {change:+.2e}{note}", flush=True)
            if apart:
                changes.append(abs(change))
        print(f"{model}: median {np.median(changes):.2e}, largest {max(changes):.2e} over {len(changes)} trials")


if __name__ == "__main__":
    main()
