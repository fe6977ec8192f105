"""Checks that a merged run folder holds the same tables and arrays as an unsharded run.

    python workflow/check_merged.py UNSHARDED MERGED

Wall-clock measurements (wall_*, heap_*, started_utc, points_computed) are the only fields two
runs of the same points may differ in; every other value and every .npy must be identical.
"""
import json
import os
import sys

WALL = ("wall", "heap", "started_utc", "points_computed")


def is_wall(key):
    return key.startswith(WALL)


def strip(v):
    if isinstance(v, dict) and is_wall(str(v.get("quantity", ""))):
        return None  # a fit of a wall-clock quantity is a measurement too
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if not is_wall(k)}
    if isinstance(v, list):
        return [strip(x) for x in v]
    return v


def csv_rows(text):
    lines = [l.split(",") for l in text.splitlines()]
    keep = [i for i, h in enumerate(lines[0]) if not is_wall(h)] if lines else []
    return [[r[i] for i in keep if i < len(r)] for r in lines]


def main(a, b):
    compared = 0
    for name in sorted(os.listdir(a)):
        pa, pb = os.path.join(a, name), os.path.join(b, name)
        if not os.path.isfile(pa) or name == "manifest.json" or is_wall(name) or name.endswith((".png", ".svg")):
            continue
        if not os.path.exists(pb):
            sys.exit(f"{name}: missing from {b}")
        if name.endswith(".json"):
            same = strip(json.load(open(pa))) == strip(json.load(open(pb)))
        elif name.endswith(".csv"):
            same = csv_rows(open(pa).read()) == csv_rows(open(pb).read())
        else:
            same = open(pa, "rb").read() == open(pb, "rb").read()
        if not same:
            sys.exit(f"{name}: {a} and {b} differ")
        compared += 1
    if compared < 3:
        sys.exit(f"only {compared} files compared")
    print(f"{compared} tables and arrays identical: {a} == {b}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
