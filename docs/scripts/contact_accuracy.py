"""Accuracy of sqdem.detect_contact on the stored independent reference set
(tests/data/contact_reference.npz), per family, for docs/validation.md.

    python docs/scripts/contact_accuracy.py
"""

import pathlib

import numpy as np

import sqdem

DATA = pathlib.Path(__file__).resolve().parents[2] / "tests" / "data" / "contact_reference.npz"


def main():
    d = np.load(DATA)
    rows = {}
    for k in range(len(d["depth"])):
        si = sqdem.Superquadric(tuple(d["shape_i"][k][:3]), tuple(d["shape_i"][k][3:]))
        sj = sqdem.Superquadric(tuple(d["shape_j"][k][:3]), tuple(d["shape_j"][k][3:]))
        size = max(si.semi_axes + sj.semi_axes)
        c = sqdem.detect_contact(si, np.zeros(3), d["q_i"][k], sj, d["x_j"][k], d["q_j"][k])
        fam = str(d["family"][k])
        r = rows.setdefault(fam, dict(n=0, touching=0, apart=0, missed=0, false=0, err=[], ang=[], it=[], fb=[],
                                      depth=[]))  # fmt: skip
        r["n"] += 1
        depth = d["depth"][k]
        if depth > 1e-9 * size:
            r["touching"] += 1
            if c is None:
                r["missed"] += 1
                continue
            r["err"].append(abs(c.overlap - depth) / depth)
            r["ang"].append(np.degrees(np.arccos(np.clip(c.normal @ d["normal"][k], -1, 1))))
            r["it"].append(c.iterations)
            r["fb"].append(c.fallback)
            r["depth"].append(depth / min(si.semi_axes + sj.semi_axes))
        elif depth < -1e-9 * size:
            r["apart"] += 1
            r["false"] += c is not None
    print(
        "| family | cases | touching / apart | missed | false contacts | depth range (of smaller semi-axis) "
        "| max overlap error | max normal error | mean iterations (cold) | fallback |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for fam, r in rows.items():
        if r["err"]:
            span = f"{min(r['depth']):.1e} – {max(r['depth']):.1e}"
            acc = f"{max(r['err']):.1e} | {max(r['ang']):.1e}° | {np.mean(r['it']):.1f} | {100 * np.mean(r['fb']):.1f}%"
        else:
            span, acc = "—", "— | — | — | —"
        print(f"| {fam} | {r['n']} | {r['touching']} / {r['apart']} | {r['missed']} | {r['false']} | {span} | {acc} |")


if __name__ == "__main__":
    main()
