"""The discharge of examples/hopper_stl.toml: particles discharged (thermo.csv's `lost`)
and the load on the hopper mesh (walls.csv, wall 1) against time, with the steady
discharge rate (a line fit between 20% and 80% of the particles out) and Beverloo's
correlation for it. Writes docs/img/hopper_stl_discharge.png and prints the figures.

    sqdem run examples/hopper_stl.toml
    python docs/scripts/hopper_discharge.py hopper_stl_output
"""

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sqdem.io.plot import read_thermo  # noqa: E402


def main(out_dir: str) -> None:
    out = Path(out_dir)
    thermo = read_thermo(out / "thermo.csv")
    walls = read_thermo(out / "walls.csv")
    t, lost = thermo["time"], thermo["lost"]
    total = lost.max()
    window = (lost >= 0.2 * total) & (lost <= 0.8 * total)
    rate = np.polyfit(t[window], lost[window], 1)[0]
    # Beverloo et al. (1961): W = C rho_b sqrt(g) (D - k d)^2.5, C = 0.58, k = 1.5 (spheres);
    # rho_b = 0.6 x 2500 kg/m^3, D = 12 mm, d = 1.8 mm (the mixture's mean volume-equivalent diameter)
    mean_mass = 2500.0 * (2 * 4 / 3 * math.pi * 0.9e-3**3 + 2 * 4 / 3 * math.pi * 1.2e-3 * 0.8e-3**2
                          + 8 * 0.8e-3**3 * 0.82) / 5  # (e = 4 cube: 0.82 of its box)  # fmt: skip
    beverloo = 0.58 * 0.6 * 2500.0 * math.sqrt(9.81) * (0.012 - 1.5 * 1.8e-3) ** 2.5 / mean_mass
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.0, 6.0), sharex=True)
    ax1.plot(t, lost, "k-", label="discharged (thermo.csv: lost)")
    tt = t[window]
    fit = np.polyfit(t[window], lost[window], 1)
    ax1.plot(tt, np.polyval(fit, tt), "r--", label=f"steady rate {rate:.0f} /s")
    mid = tt.mean()
    ax1.plot([mid - 0.05, mid + 0.05], np.polyval(fit, mid) + beverloo * np.array([-0.05, 0.05]), "b:",
             label=f"Beverloo {beverloo:.0f} /s")  # fmt: skip
    ax1.set_ylabel("particles discharged")
    ax1.legend()
    ax2.plot(walls["time"], walls["wall1_fz"] * 1e3, "k-", label="on the hopper (mesh)")
    ax2.plot(walls["time"], walls["wall0_fz"] * 1e3, "g-", label="on the gate")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("vertical load (mN)")
    ax2.legend()
    fig.tight_layout()
    img = Path(__file__).parents[1] / "img" / "hopper_stl_discharge.png"
    fig.savefig(img, dpi=110)
    # at rest on the closed gate (before it opens at 0.2 s): the hopper and the gate carry the weight
    rest = (walls["time"] > 0.15) & (walls["time"] < 0.2)
    carried = -(walls["wall0_fz"][rest] + walls["wall1_fz"][rest]).mean()
    from sqdem import Simulation

    inserted = Simulation.from_case(Path(__file__).parents[2] / "examples" / "hopper_stl.toml")  # (its particles)
    weight = float(inserted.store.array("mass").sum()) * 9.81
    print(f"at rest: hopper + gate carry {carried * 1e3:.2f} mN of the weight {weight * 1e3:.2f} mN")
    print(f"{int(total)} discharged; steady rate {rate:.0f} particles/s ({rate * mean_mass * 1e3:.1f} g/s); "
          f"Beverloo {beverloo:.0f}/s; first out at {t[np.argmax(lost > 0)]:.3f} s; wrote {img}")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "hopper_stl_output")
