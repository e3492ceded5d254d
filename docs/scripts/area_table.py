"""Print the table of eq. 17 (the note's area approximation) and of sqdem's default
against the exact area, for docs/validation.md.

    python docs/scripts/area_table.py
"""

from sqdem import Superquadric

SHAPES = [
    ((1, 1, 1), (2, 2)), ((1, 1, 1), (3, 3)), ((1, 1, 1), (4, 4)), ((1, 1, 1), (6, 6)),
    ((1, 1, 1), (10, 10)), ((1, 1, 1), (20, 20)), ((1, 1, 1), (100, 100)),
    ((1, 2, 3), (2, 2)), ((1, 2, 3), (4, 4)), ((1, 2, 3), (10, 10)),
    ((1, 1, 3), (2, 8)), ((1, 1, 3), (8, 2)), ((2, 2, 1), (4, 10)), ((1, 1, 5), (4, 4)),
]  # fmt: skip

print("| a, b, c | e1, e2 | exact area | eq. 17 (seed) error | default error |")
print("| --- | --- | --- | --- | --- |")
for axes, blk in SHAPES:
    s = Superquadric(axes, blk)
    exact = s.surface_area("exact")
    seed = s.surface_area("seed") / exact - 1
    default = s.surface_area() / exact - 1
    print(f"| {axes} | {blk} | {exact:.10g} | {100 * seed:+.2f}% | {default:+.1e} |")
