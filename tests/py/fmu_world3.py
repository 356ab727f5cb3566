"""The world FMUs' FMI 3.0 artifacts in fmpy against their FMI 2.0 ones (fmu/tests/fmpy.rs runs
this).

Usage: fmu_world3.py SHIP.fmu SHIP-fmi3.fmu VEHICLE.fmu VEHICLE-fmi3.fmu. Simulates each alone
for 5 s in 5 ms steps (the vehicle holds its start point over the deck of its start values) and
prints one JSON line: per model the number of samples compared, the largest difference between
the two versions, and whether the outputs moved at all.
"""
import json
import sys

import numpy as np
from fmpy import simulate_fmu


def compare(fmu2, fmu3, outputs):
    r2 = simulate_fmu(fmu2, stop_time=5.0, step_size=0.005, output=outputs, output_interval=0.005)
    r3 = simulate_fmu(fmu3, stop_time=5.0, step_size=0.005, output=outputs, output_interval=0.005)
    diff, moved = 0.0, False
    for name in outputs:
        a, b = np.asarray(r2[name], dtype=float), np.asarray(r3[name], dtype=float)
        n = min(len(a), len(b))
        both = np.isfinite(a[:n]) & np.isfinite(b[:n])
        if not np.array_equal(np.isfinite(a[:n]), np.isfinite(b[:n])):
            diff = float("inf")
        elif both.any():
            diff = max(diff, float(np.max(np.abs(a[:n][both] - b[:n][both]))))
        moved |= bool(both.any() and np.ptp(a[:n][both]) > 0)
    return {"samples": int(min(len(r2), len(r3))), "max_diff": diff, "moved": moved}


def main():
    ship2, ship3, veh2, veh3 = sys.argv[1:5]
    ship = compare(ship2, ship3, ["deck.position.x", "deck.velocity.z", "deck.attitude.phi",
                                  "deck.omega.y", "deck.alpha.z"])
    vehicle = compare(veh2, veh3, ["imu.specific_force.z", "imu.gyro.x", "attitude.qz",
                                   "vehicle.position.z", "truth.x", "det0.azimuth",
                                   "frame.counter", "autonomy.enable"])
    print(json.dumps({"ship": ship, "vehicle": vehicle}))


if __name__ == "__main__":
    main()
