#!/usr/bin/env python3
"""A model of the neighbour search over one particle snapshot: candidates, rows and table slots
per real neighbour for today's scheme and for the alternatives of src/neighbours.rs's docs
("Tried and not adopted"). A model, not the engine: no wall mirrors, cells unclamped, the table's
row hash is lowbias32 of (grid, y, z) as in src/neighbours.rs but the grids' keys differ. It
ranks schemes by counts; times come from the engine (bench) and the CPU twin (neighbour_probe).

    headless --scene dam_break --backend cpu --particles 8000 --time 0.5 --out run --snapshot-every 100
    python3 scripts/neighbour_model.py run/particles_000600.ply      # about a minute per scheme

Schemes: levels by h (fixed ratio 2 from h_min, as the engine, or cut at the gaps of a 64-bin
histogram of h by a dynamic program), exact per level or "cumulative" (each level's grid also
holds the finer levels' particles; a particle searches its own level's grid and the coarser
levels only), cells of R/k (k cells per search radius) and optionally narrower along x alone.
"""
import math
import struct
import sys

SUPPORT, SLACK = 2.0, 1.02


def bits(x):
    return struct.unpack("<I", struct.pack("<f", x))[0]


def from_bits(b):
    return struct.unpack("<f", struct.pack("<I", b))[0]


def lowbias32(x):
    x &= 0xFFFFFFFF
    x ^= x >> 16
    x = (x * 0x7FEB352D) & 0xFFFFFFFF
    x ^= x >> 15
    x = (x * 0x846CA68B) & 0xFFFFFFFF
    x ^= x >> 16
    return x


def load(path):
    text = open(path).read()
    body = text.split("end_header\n")[1]
    # x y z vx vy vz mass density h flags (the runner's PLY snapshot)
    return [tuple(float(v) for v in (f[0], f[1], f[2], f[8])) for f in (l.split() for l in body.splitlines() if l)]


def fixed_levels(h_min, count, ratio=2.0):
    return [h_min * ratio**l for l in range(count)]


def fitted_levels(hs, count):
    """Thresholds at bin edges minimising sum over particles of 2^(3 d / 16), d = bins below the
    top of their level (the volume searched against the volume needed)."""
    h_min = min(hs)
    key = bits(h_min) >> 19
    counts = [0] * 64
    for h in hs:
        counts[min(max((bits(h) >> 19) - key, 0), 63)] += 1
    weight = [2 ** (3 * d / 16) for d in range(64)]
    inf = float("inf")
    best, cuts = [0.0] + [inf] * 64, []
    for _ in range(count):
        nxt, frm = [inf] * 65, [0] * 65
        for q in range(65):
            cost, top = 0.0, None
            for p in range(q, -1, -1):
                if best[p] + cost < nxt[q]:
                    nxt[q], frm[q] = best[p] + cost, p
                if p == 0:
                    break
                if counts[p - 1] and top is None:
                    top = p - 1
                if top is not None:
                    cost += counts[p - 1] * weight[top - (p - 1)]
        best = nxt
        cuts.append(frm)
    starts, q = [], 64
    for frm in reversed(cuts):
        starts.append(frm[q])
        q = frm[q]
    starts.reverse()
    return [h_min if l == 0 else (3.4e38 if s >= 64 else from_bits((key + s) << 19)) for l, s in enumerate(starts)]


def model(ps, thresholds, cumulative, k=2.0, x_split=1, buckets_per_entry=2):
    def level_of(h):
        l = 0
        while l + 1 < len(thresholds) and h >= thresholds[l + 1]:
            l += 1
        return l

    levels = [level_of(p[3]) for p in ps]
    h_hi = [0.0] * len(thresholds)
    for p, l in zip(ps, levels):
        h_hi[l] = max(h_hi[l], p[3])
    used = [l for l in range(len(h_hi)) if h_hi[l] > 0]
    cell = {l: SUPPORT * SLACK * h_hi[l] / k for l in used}
    grids = {}  # (grid id, level) -> {(x, y, z): [particles]}

    def add(g, l, i):
        c, p = cell[l], ps[i]
        key = (math.floor(p[0] * x_split / c), math.floor(p[1] / c), math.floor(p[2] / c))
        grids.setdefault((g, l), {}).setdefault(key, []).append(i)

    for i, l in enumerate(levels):
        if cumulative:
            for g in (m for m in used if m >= l):
                add(0, g, i)
            if l > 0:
                add(1, l, i)
        else:
            add(1, l, i)
    entries = sum(len(v) for grid in grids.values() for v in grid.values())
    table = 1
    while table < buckets_per_entry * entries:
        table *= 2

    def row_hash(g, y, z):
        return lowbias32((y * 0x9E3779B1) ^ (z * 0x85EBCA77) ^ ((g[0] * 16 + g[1]) * 0xC2B2AE3D))

    occupancy = [0] * table
    for g, grid in grids.items():
        for (x, y, z), members in grid.items():
            occupancy[(x + row_hash(g, y, z)) % table] += len(members)
    rows = slots = candidates = neighbours = 0
    for a, pa in enumerate(ps):
        la = levels[a]
        if cumulative:
            searches = [((0, la), la)] + [((1, l), l) for l in used if l > la]
        else:
            searches = [((1, l), l) for l in used]
        for g, l in searches:
            c = cell[l]
            r = SUPPORT * max(pa[3], h_hi[l]) * SLACK / c
            px, py, pz = pa[0] / c, pa[1] / c, pa[2] / c
            grid = grids.get(g, {})
            for z in range(math.floor(pz - r), math.floor(pz + r) + 1):
                dz = max(z - pz, pz - z - 1, 0)
                for y in range(math.floor(py - r), math.floor(py + r) + 1):
                    dy = max(y - py, py - y - 1, 0)
                    d2 = dy * dy + dz * dz
                    if d2 >= r * r:
                        continue
                    w = math.sqrt(r * r - d2)
                    x0, x1 = math.floor((px - w) * x_split), math.floor((px + w) * x_split)
                    rows += 1
                    h = row_hash(g, y, z)
                    for x in range(x0, x1 + 1):
                        slots += occupancy[(x + h) % table]
                        for b in grid.get((x, y, z), ()):
                            candidates += 1
                            if b == a:
                                continue
                            pb = ps[b]
                            s = SUPPORT * max(pa[3], pb[3])
                            if (pa[0] - pb[0]) ** 2 + (pa[1] - pb[1]) ** 2 + (pa[2] - pb[2]) ** 2 < s * s:
                                neighbours += 1
    n, nb = len(ps), max(neighbours, 1)
    return len(used), candidates / nb, rows / n, slots / nb, entries / n


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: neighbour_model.py SNAPSHOT.ply (a dam_break snapshot of the headless runner)")
    ps = load(sys.argv[1])
    hs = [p[3] for p in ps]
    print(f"{sys.argv[1]}: {len(ps)} particles, h_max / h_min {max(hs) / min(hs):.2f}")
    schemes = [
        ("levels x2 from h_min, 4 (the engine)", fixed_levels(min(hs), 4), False, {}),
        ("4 levels fitted to h", fitted_levels(hs, 4), False, {}),
        ("6 levels fitted to h", fitted_levels(hs, 6), False, {}),
        ("4 fitted, cumulative", fitted_levels(hs, 4), True, {}),
        ("4 fitted, cumulative, x cells / 4, 8 buckets per entry", fitted_levels(hs, 4), True, {"x_split": 4, "buckets_per_entry": 8}),
    ]
    print("| scheme | levels used | candidates / neighbour | rows / particle | table slots / neighbour | grid entries / particle |")
    print("|---|---|---|---|---|---|")
    for name, thresholds, cumulative, options in schemes:
        used, cand, rows, slots, entries = model(ps, thresholds, cumulative, **options)
        print(f"| {name} | {used} | {cand:.2f} | {rows:.1f} | {slots:.2f} | {entries:.2f} |", flush=True)


if __name__ == "__main__":
    main()
