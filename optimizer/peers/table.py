#!/usr/bin/env python3
"""The quality table of docs/ARCHITECTURE.md from JSON lines of `optimizer bench-quality --out`
and `peers.py --out`: per function and peer the median and quartiles of the final simple regret,
the mean rank of the peers by median regret (ties share their rank), the time per suggestion,
and how many functions each peer loses to the reference one (`--reference`).

    python3 optimizer/peers/table.py ours.jsonl peers.jsonl --reference "slimdog budget"

Only the seeds every listed peer ran on a function are used for that function, so the medians
compare the same seeds. Standard library only.
"""
import argparse
import json
import math
from collections import defaultdict


def quantile(v, q):
    v = sorted(v)
    if not v:
        return math.nan
    pos = q * (len(v) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    ap.add_argument("--reference", default="slimdog budget")
    ap.add_argument("--peers", default=None, help="comma list: only these peers")
    ap.add_argument("--wide", action="store_true",
                    help="one row per function, one column per peer: median [q25, q75]")
    args = ap.parse_args()
    runs = defaultdict(dict)  # (function, peer) -> seed -> row
    order_f, order_p = [], []
    for path in args.files:
        with open(path) as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                r = json.loads(line)
                if args.peers and r["peer"] not in args.peers.split(","):
                    continue
                runs[(r["function"], r["peer"])][r["seed"]] = r
                if r["function"] not in order_f:
                    order_f.append(r["function"])
                if r["peer"] not in order_p:
                    order_p.append(r["peer"])
    ranks = defaultdict(list)
    losses = defaultdict(int)
    compared = defaultdict(int)
    wide = {}
    if not args.wide:
        print("| function | peer | seeds | median | q25 | q75 | ms per suggestion (wall) | ms (CPU) |")
        print("|---|---|---|---|---|---|---|---|")
    for fn in order_f:
        peers = [p for p in order_p if (fn, p) in runs]
        common = set.intersection(*(set(runs[(fn, p)]) for p in peers))
        med = {}
        for p in peers:
            rows = [runs[(fn, p)][s] for s in sorted(common)]
            reg = [r["regret"] for r in rows]
            med[p] = quantile(reg, 0.5)
            ms = 1e3 * sum(r["seconds_per_suggestion"] for r in rows) / max(len(rows), 1)
            cpu = [r.get("cpu_seconds_per_suggestion") for r in rows]
            cpu = ("-" if any(c is None for c in cpu) or not cpu
                   else f"{1e3 * sum(cpu) / len(cpu):.1f}")
            wide[(fn, p)] = (f"{med[p]:.3g} [{quantile(reg, 0.25):.3g}, {quantile(reg, 0.75):.3g}]",
                             len(rows))
            if not args.wide:
                print(f"| {fn} | {p} | {len(rows)} | {med[p]:.4g} | {quantile(reg, 0.25):.4g} | "
                      f"{quantile(reg, 0.75):.4g} | {ms:.1f} | {cpu} |")
        ordered = sorted(peers, key=lambda p: med[p])
        i = 0
        while i < len(ordered):
            j = i
            while j + 1 < len(ordered) and med[ordered[j + 1]] == med[ordered[i]]:
                j += 1
            for k in range(i, j + 1):
                ranks[ordered[k]].append((i + j) / 2 + 1)
            i = j + 1
        if args.reference in med:
            for p in peers:
                if p != args.reference:
                    compared[p] += 1
                    if med[args.reference] < med[p]:
                        losses[p] += 1
    if args.wide:
        print("| function (seeds) | " + " | ".join(order_p) + " |")
        print("|---" * (len(order_p) + 1) + "|")
        for fn in order_f:
            seeds = max(wide.get((fn, p), ("", 0))[1] for p in order_p)
            cells = [wide.get((fn, p), ("-", 0))[0] for p in order_p]
            print(f"| {fn} ({seeds}) | " + " | ".join(cells) + " |")
        print()
        print("| peer | ms per suggestion (wall, mean over all runs) | ms (CPU) |")
        print("|---|---|---|")
        for p in order_p:
            rows = [r for (fn, q), d in runs.items() if q == p for r in d.values()]
            ms = 1e3 * sum(r["seconds_per_suggestion"] for r in rows) / max(len(rows), 1)
            cpu = [r.get("cpu_seconds_per_suggestion") for r in rows]
            cpu = ("-" if any(c is None for c in cpu) or not cpu
                   else f"{1e3 * sum(cpu) / len(cpu):.1f}")
            print(f"| {p} | {ms:.1f} | {cpu} |")
    print()
    print(f"| peer | mean rank | functions | functions where {args.reference} has the lower median |")
    print("|---|---|---|---|")
    for p in sorted(order_p, key=lambda p: sum(ranks[p]) / max(len(ranks[p]), 1)):
        beat = f"{losses[p]} of {compared[p]}" if p != args.reference else "-"
        print(f"| {p} | {sum(ranks[p]) / max(len(ranks[p]), 1):.2f} | {len(ranks[p])} | {beat} |")


if __name__ == "__main__":
    main()
