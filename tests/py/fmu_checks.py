"""fmpy checks of the deckland FMU (fmu/tests/fmpy.rs runs this).

Usage: fmu_checks.py FMU. Validates it, then, through fmpy's FMU2Slave: two instances at once
stay independent; calls out of order return an error and the host lives; a forced panic returns
an error and the host lives; the FMU state calls work; fmi2Reset brings an instance back. Prints one JSON line of results.
"""
import json
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu


def main():
    fmu = sys.argv[1]
    out = {"validate": validate_fmu(fmu)}
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(fmu)

    def slave(name):
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        return s

    def init(s):
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()

    def run(s, t0, n, fz):
        t = t0
        for _ in range(n):
            s.setReal([vr["imu.specific_force.z"]], [fz])
            s.doStep(t, 0.005)
            t += 0.005
        return t

    # Out of order: a step before initialisation.
    a = slave("a")
    try:
        a.doStep(0.0, 0.005)
        out["out_of_order"] = "accepted"
    except FMICallException as e:
        out["out_of_order"] = "error"
    init(a)

    # Two instances: different parameters, independent outputs.
    b = slave("b")
    b.setReal([vr["vehicle.mass"]], [2.0])
    init(b)
    run(a, 0.0, 20, -9.81)
    run(b, 0.0, 20, -9.81)
    out["mass"] = [a.getReal([vr["vehicle.mass"]])[0], b.getReal([vr["vehicle.mass"]])[0]]

    # State get/set/free through fmpy (the exact rollback mid-approach is checked natively, in
    # fmu/tests/equal.rs, where frames drive the estimate).
    state = a.getFMUstate()
    run(a, 0.1, 10, -9.7)
    a.setFMUstate(state)
    a.freeFMUstate(state)
    out["state_calls_ok"] = True

    # Reset: back to instantiated, then a fresh initialisation works.
    a.reset()
    init(a)
    run(a, 0.0, 5, -9.81)
    out["reset_ok"] = True

    # A forced panic inside fmi2DoStep: an error, and the host (this process) lives.
    c = slave("c")
    c.setBoolean([vr["test.panic_in_do_step"]], [True])
    init(c)
    try:
        c.doStep(0.0, 0.005)
        out["panic"] = "accepted"
    except FMICallException:
        out["panic"] = "error"
    # b is unaffected.
    run(b, 0.1, 5, -9.81)
    out["alive_after_panic"] = True
    for s in (a, b):
        s.terminate()
        s.freeInstance()
    c.freeInstance()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
