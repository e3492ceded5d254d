"""Cost of constructing a Superquadric and of its properties (first evaluation), and of
the default surface area of an already constructed shape (first call: the area is cached
per shape) over the blockiness range, the figure the tests no longer time.

python benchmarks/bench_shape.py
"""

import os
import platform
import time

import numpy as np

from sqdem import Superquadric


def per_call(fn, n):
    t0 = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t0) / n


def main():
    rng = np.random.default_rng(1)
    axes = rng.uniform(0.5e-3, 3e-3, (2000, 3))
    blk = rng.uniform(2, 20, (2000, 2))
    n = len(axes)
    rows = [
        ("construct + validate", lambda i: Superquadric(axes[i], blk[i])),
        ("construct + volume", lambda i: Superquadric(axes[i], blk[i]).volume),
        ("construct + inertia", lambda i: Superquadric(axes[i], blk[i]).inertia(2500.0)),
        ("construct + bounding_radius", lambda i: Superquadric(axes[i], blk[i]).bounding_radius),
        ("construct + surface_area()", lambda i: Superquadric(axes[i], blk[i]).surface_area()),
        ("construct + surface_area('exact')", lambda i: Superquadric(axes[i], blk[i]).surface_area("exact")),
        (
            "construct + all of the above (defaults)",
            lambda i: (
                s := Superquadric(axes[i], blk[i]),
                s.volume,
                s.inertia(2500.0),
                s.bounding_radius,
                s.surface_area(),
            ),
        ),
    ]
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, Python {platform.python_version()}")
    print("| operation | µs per shape |")
    print("| --- | --- |")
    for name, fn in rows:
        reps = n if "exact" not in name else 200
        print(f"| {name} | {1e6 * per_call(fn, reps):.1f} |")
    area_of_constructed_shapes()


def area_of_constructed_shapes(n=50, repeats=20):
    """surface_area() (default method) of shapes built beforehand, each called once:
    semi-axes (1, 2, 3), e1 = 2..90 in n steps, e2 = e1 + 1; fresh shapes in each of
    ``repeats`` rounds (the area is cached per shape); median and worst round."""
    rounds = []
    for _ in range(repeats):
        shapes = [Superquadric((1.0, 2.0, 3.0), (e, e + 1.0)) for e in np.linspace(2.0, 90.0, n)]
        rounds.append(per_call(lambda i, shapes=shapes: shapes[i].surface_area(), n))
    rounds = 1e6 * np.array(rounds)
    print()
    print(f"| surface_area() of a constructed shape, first call ({n} shapes, e = 2..90, {repeats} rounds) "
          "| µs per shape |")  # fmt: skip
    print("| --- | --- |")
    print(f"| median round | {np.median(rounds):.1f} |")
    print(f"| slowest round | {rounds.max():.1f} |")


if __name__ == "__main__":
    main()
