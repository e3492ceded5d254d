"""Writes the LIGGGHTS include files of sqdem's bed benchmark (`sqdem bench bed --side 14
--layers 10`): <prefix>.vars (box, wall half-width, the sphere/superquadric switches) and
<prefix>.atoms (the exact initial positions, orientations and velocities of
sqdem.bench.build_bed(shape, side, layers), seed 1).

    python make_bed_init.py e4 [--side 14] [--layers 10] [--prefix bed_e4]
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from lig_common import SHAPES, style_vars, write_atoms, write_vars  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("shape", choices=sorted(SHAPES))
    ap.add_argument("--side", type=int, default=14)
    ap.add_argument("--layers", type=int, default=10)
    ap.add_argument("--prefix", default=None, help="output prefix (default bed_<shape>)")
    a = ap.parse_args()
    import sqdem.bench as bench

    sim = bench.build_bed(a.shape, a.side, a.layers)
    st = sim.state()
    order = st.ids.argsort()
    lo, hi = sim.domain.lo, sim.domain.hi
    hw = bench.half_width(a.shape, a.side)
    prefix = a.prefix or f"bed_{a.shape}"
    values = {
        "xlo": lo[0],
        "xhi": hi[0],
        "ylo": lo[1],
        "yhi": hi[1],
        "zlo": lo[2],
        "zhi": hi[2],
        "hw": hw,
        "mhw": -hw,
        "nparticles": len(order),
        **style_vars(a.shape),
    }
    note = (
        f"sqdem.bench.build_bed({a.shape!r}, {a.side}, {a.layers}) (seed 1): {len(order)} particles, "
        f"walls z = 0 and x, y = +-{hw}"
    )
    write_vars(prefix + ".vars", values, note)
    write_atoms(
        prefix + ".atoms",
        a.shape,
        st.positions[order],
        st.orientations[order],
        st.velocities[order],
        st.angular_velocities[order],
        note,
    )
    print(f"{prefix}.vars, {prefix}.atoms: {len(order)} particles, hw = {hw} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
