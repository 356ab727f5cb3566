"""The all-FMU chain in fmucontainer (fmu/tests/fmpy.rs runs this).

Usage: fmu_chain.py DIR SHIP.fmu VEHICLE.fmu DECKLAND.fmu. Builds the container DIR/chain.fmu
with fmucontainer (fmu-manipulation-toolbox) from the three FMI 2.0 FMUs, ports linked by name
and parameters exposed, then simulates it in fmpy for several ship phases and seeds. Prints one
JSON line: per run the vehicle's outcome and touchdown, the flight phase at the end, and the RMS
position error of the estimate against the vehicle's truth during the approach.
"""
import json
import math
import os
import shutil
import subprocess
import sys

from fmpy import simulate_fmu


def main():
    out_dir, ship, vehicle, deckland = sys.argv[1:5]
    os.makedirs(out_dir, exist_ok=True)
    names = []
    for src, name in [(ship, "ship.fmu"), (vehicle, "vehicle.fmu"), (deckland, "deckland.fmu")]:
        shutil.copy(src, os.path.join(out_dir, name))
        names.append(name)
    with open(os.path.join(out_dir, "chain.json"), "w") as f:
        json.dump({"name": "chain.fmu", "step_size": 0.005, "fmu": names}, f)
    tool = os.path.join(os.path.dirname(sys.executable), "fmucontainer")
    build = subprocess.run([tool, "-container", "chain.json", "-auto-parameter"],
                           cwd=out_dir, capture_output=True, text=True)
    log = build.stdout + build.stderr
    if build.returncode != 0 or not os.path.exists(os.path.join(out_dir, "chain.fmu")):
        print(log)
        sys.exit(1)
    links = sum(1 for line in log.splitlines() if "AUTO LINK" in line)
    runs = []
    for seed, offset in [(1, 0.0), (2, 11.3), (3, 27.9)]:
        outputs = ["outcome", "touchdown.safe", "touchdown.t", "touchdown.vertical_speed",
                   "touchdown.horizontal_speed", "touchdown.miss", "phase",
                   "estimate.x", "estimate.y", "estimate.z", "truth.x", "truth.y", "truth.z"]
        r = simulate_fmu(os.path.join(out_dir, "chain.fmu"), stop_time=25.0, step_size=0.005,
                         output=outputs, output_interval=0.05,
                         start_values={"ship.time_offset": offset, "ship.seed": seed,
                                       "vehicle.seed": seed})
        err = [sum((row["estimate." + a] - row["truth." + a]) ** 2 for a in "xyz")
               for row in r if row["phase"] in (2, 3) and row["outcome"] == 0]
        last = r[-1]
        runs.append({
            "seed": seed, "time_offset": offset,
            "outcome": {0: "flying", 1: "landed", 2: "crashed"}[int(last["outcome"])],
            "safe": bool(last["touchdown.safe"]),
            "touchdown_t": float(last["touchdown.t"]),
            "vertical_speed": float(last["touchdown.vertical_speed"]),
            "horizontal_speed": float(last["touchdown.horizontal_speed"]),
            "miss": float(last["touchdown.miss"]),
            "final_phase": int(last["phase"]),
            "approach_rms_position_error": math.sqrt(sum(err) / len(err)) if err else None,
        })
    print(json.dumps({"links": links, "runs": runs}))


if __name__ == "__main__":
    main()
