"""fmi2DoStep from fmpy (fmu/benches/dostep.rs runs this): the same loop as the native bench,
a 5 ms step with one IMU sample and one frame of 4 markers, hovering 1.2 m over the deck.

Usage: bench_fmu.py FMU
"""
import math
import sys
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def main():
    fmu = sys.argv[1]
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {v.name: v.start for v in md.modelVariables}
    mount = [float(start[f"camera.mount.{a}"]) for a in "xyz"]
    n = int(start["markers.count"])
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.setReal([vr["imu.specific_force.z"]], [-9.80665])
    for i in range(n):
        b = [float(start[f"marker{i}.{a}"]) for a in "xyz"]
        p = [b[0] - mount[0], b[1] - mount[1], 1.2 + b[2] - mount[2]]
        s.setReal([vr[f"det{i}.azimuth"], vr[f"det{i}.depression"]],
                  [math.atan(p[1] / p[2]), math.atan(-p[0] / p[2])])
        s.setBoolean([vr[f"det{i}.valid"], vr[f"det{i}.rate_valid"]], [True, True])
    times = []
    for k in range(4400):
        t = k * 0.005
        t0 = time.perf_counter()
        s.setInteger([vr["frame.counter"]], [k + 1])
        s.setReal([vr["frame.t_capture"]], [t])
        s.doStep(t, 0.005)
        if k >= 400:
            times.append(time.perf_counter() - t0)
    assert s.getBoolean([vr["estimate.valid"]])[0]
    s.terminate()
    s.freeInstance()
    print(f"fmu: fmi2DoStep from fmpy (with its two input setters): p50 {np.median(times) * 1e6:.1f} µs, "
          f"p90 {np.percentile(times, 90) * 1e6:.1f} µs")


if __name__ == "__main__":
    main()
