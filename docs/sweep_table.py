#!/usr/bin/env python3
"""A `deckland campaign --sweep` sweep.json of the full-scale-ss4 scenario as a Markdown table with
the WMO sea state by significant wave height and the wind over the deck for the ship's speed due
north. Each cell's sea is the one it flew (`sea` in sweep.json); sweeps written before it was
recorded are read as Hs = 1.9 m x amplitude factor, Tp = 8.8 s x period factor, waves 60 deg,
ship 5 m/s.

    python3 docs/sweep_table.py out/sweep-ss/sweep.json
"""
import json,sys
s=json.load(open(sys.argv[1]))
def ss(h):
    for n,hi in ((1,0.1),(2,0.5),(3,1.25),(4,2.5),(5,4.0),(6,6.0)):
        if h<=hi: return n
    return 7
print("| sea state | Hs m | Tp s | waves deg | ship m/s | wind m/s (over the deck) | safe | landed | aborted | crashed | timeout | mean \\|v_z\\| m/s | max \\|v_z\\| m/s | mean miss m | p95 miss m | mean time to touchdown s |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for c in s["cells"]:
    sea=c.get("sea") or {"hs":1.9*c["amplitude"],"tp":8.8*c["period"],"wave_direction_deg":60.0,"ship_speed":5.0}
    hs=sea["hs"]; tp=sea["tp"]; w=c["wind"]; rel=w-sea["ship_speed"]
    over = "calm" if abs(rel)<1e-9 else (f"{-rel:g} head" if rel<0 else f"{rel:g} tail")
    f=lambda v,k=1: "–" if v is None else f"{v*k:.2f}"
    print(f"| SS{ss(hs)} | {hs:g} | {tp:.1f} | {sea['wave_direction_deg']:g} | {sea['ship_speed']:g} | {w:g} ({over}) | {100*c['success_rate']:.0f} % | {c['landed']} | {c['aborted']} | {c['crashed']} | {c['timeout']} | {f(c['vertical_speed_mean'])} | {f(c['vertical_speed_max'])} | {f(c['miss_mean'])} | {f(c['miss_p95'])} | {f(c.get('time_to_touchdown_mean'))} |")
