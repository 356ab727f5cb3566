"""Co-simulation in fmpy: the deckland FMU lands a vehicle on a moving deck, where the ship
motion and the vehicle (with its IMU and camera) are models written here, in Python, not
deckland's Rust world. fmu/tests/fmpy.rs runs this.

Usage: fmu_cosim.py FMU SEED [INNER] (an FMI 2.0 or 3.0 FMU; INNER is `rate-loop`, the default,
or `attitude-lag`: the attitude follows its command through a first-order lag of 0.08 s with no
rate loop, so the body rate steps when the command steps). Prints one JSON line: outcome,
touchdown velocity relative to the deck, miss distance, tilt, and whether the touchdown is safe
(paper criteria).
"""
import json
import math
import sys

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

G = 9.80665
# DEBUG=1 prints the estimate against the truth every 0.5 s; NOISE=0 turns the IMU noise off.
NOISE = float(__import__("os").environ.get("NOISE", "1"))
DEBUG = bool(__import__("os").environ.get("DEBUG"))


def rot(roll, pitch, yaw):
    """Body (or deck) to NED, ZYX Euler angles."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    return np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])


def quat_of(r):
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1])
    return w, x, y, z


class Ship:
    """A deck on a Stewart-platform-like motion: small surge, sway, heave and rotations."""

    def __init__(self, phase):
        self.phase = phase

    def pose(self, t):
        w = lambda period, ph: 2 * math.pi * t / period + ph + self.phase
        pos = np.array([0.10 * math.sin(w(17, 0)), 0.10 * math.sin(w(17, 1.05)),
                        0.05 * math.sin(w(15, 2.1))])
        att = (math.radians(5) * math.sin(w(20, 0.5)), math.radians(5) * math.sin(w(20, 1.6)),
               math.radians(2) * math.sin(w(20, 0)))
        return pos, rot(*att)


class Vehicle:
    """A multirotor: attitude and thrust follow their commands through lags; drag; in hold, the
    autopilot flies back to its hold point."""

    def __init__(self, mass, p0, attitude_lag=False):
        self.attitude_lag = attitude_lag
        self.m, self.p, self.v = mass, np.array(p0, float), np.zeros(3)
        self.att = np.zeros(3)
        self.rate = np.zeros(3)
        self.thrust = mass * G
        self.hold_point = np.array(p0, float)

    def step(self, dt, mode, cmd):
        if mode == 1:  # attitude
            thrust_c, att_c = cmd[0], np.array(cmd[1:4])
        elif mode == 2:  # idle
            thrust_c, att_c = 0.0, self.att.copy()
        else:  # hold: PD on position, then to thrust and tilt
            a_c = 1.44 * (self.hold_point - self.p) - 2.2 * self.v
            f = self.m * (a_c - np.array([0, 0, G]))
            thrust_c = float(np.linalg.norm(f))
            yaw = self.att[2]
            fb = rot(0, 0, yaw).T @ f
            att_c = np.array([math.asin(max(-0.5, min(0.5, fb[1] / thrust_c))),
                              math.atan2(-fb[0], -fb[2]), yaw])
        # Attitude follows its command with 0.08 s, the rate its demand with 0.03 s (as an
        # autopilot's attitude and rate loops do): the gyro is continuous. Or, with no rate
        # loop, the rate is the demand itself and steps with the command.
        rate_c = (att_c - self.att) / 0.08
        if self.attitude_lag:
            self.rate = rate_c
        else:
            self.rate = self.rate + dt * (rate_c - self.rate) / 0.03
        rate = self.rate
        self.att = self.att + dt * rate
        self.thrust += dt * (thrust_c - self.thrust) / 0.05
        r = rot(*self.att)
        acc = np.array([0, 0, G]) + r @ np.array([0, 0, -self.thrust / self.m]) - 0.03 * self.v
        self.v = self.v + dt * acc
        self.p = self.p + dt * self.v
        # IMU: specific force and body rates (Euler kinematics).
        f_b = r.T @ (acc - np.array([0, 0, G]))
        ph, th = self.att[0], self.att[1]
        e = np.array([[1, 0, -math.sin(th)],
                      [0, math.cos(ph), math.sin(ph) * math.cos(th)],
                      [0, -math.sin(ph), math.cos(ph) * math.cos(th)]])
        return f_b, e @ rate, r


class Fmi3:
    """The FMI 2.0 calls this script makes, on an FMI 3.0 slave."""

    def __init__(self, s):
        self.s = s
        self.setReal, self.getReal = s.setFloat64, s.getFloat64
        self.setInteger, self.getInteger = s.setInt32, s.getInt32
        self.setBoolean, self.getBoolean = s.setBoolean, s.getBoolean
        self.terminate, self.freeInstance = s.terminate, s.freeInstance

    def doStep(self, t, h):
        self.s.doStep(currentCommunicationPoint=t, communicationStepSize=h)


def open_slave(fmu, md):
    """An initialised co-simulation slave of either FMI version."""
    kw = dict(guid=md.guid, unzipDirectory=extract(fmu),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="deckland")
    if md.fmiVersion.startswith("3"):
        s = FMU3Slave(**kw)
        s.instantiate()
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        return Fmi3(s)
    s = FMU2Slave(**kw)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s


def main():
    fmu, seed = sys.argv[1], int(sys.argv[2])
    inner = sys.argv[3] if len(sys.argv) > 3 else "rate-loop"
    if inner not in ("rate-loop", "attitude-lag"):
        sys.exit(f"fmu_cosim.py: INNER must be rate-loop or attitude-lag, not {inner!r}")
    rng = np.random.default_rng(seed)
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {v.name: v.start for v in md.modelVariables}
    mount = np.array([float(start[f"camera.mount.{a}"]) for a in "xyz"])
    n_markers = int(start["markers.count"])
    markers = [np.array([float(start[f"marker{m}.{a}"]) for a in "xyz"]) for m in range(n_markers)]
    mass = float(start["vehicle.mass"])

    s = open_slave(fmu, md)

    ship = Ship(rng.uniform(0, 2 * math.pi))
    d0, _ = ship.pose(0.0)
    veh = Vehicle(mass, d0 + np.array([-0.3, 0.2, -1.2]) + rng.normal(0, [0.1, 0.1, 0.05]),
                  attitude_lag=inner == "attitude-lag")
    cmd_vr = [vr[f"command.{n}"] for n in ("thrust", "roll", "pitch", "yaw")]
    mode, cmd = 0, [mass * G, 0, 0, 0]
    frames, counter = [], 0
    t, h, dt = 0.0, 0.005, 0.001
    f_b, gyro, r_ib = np.array([0, 0, -G]), np.zeros(3), np.eye(3)
    result = {"outcome": "timeout"}
    next_frame = 0.0
    while t < 25.0:
        # Camera at 30 Hz, 30 ms latency: bearings of the visible lights, unlabelled.
        if t + 1e-9 >= next_frame:
            next_frame += 1 / 30
            d, r_id = ship.pose(t)
            dets = []
            for b in markers:
                p_h = r_ib.T @ (d + r_id @ b - veh.p) - mount
                sx, sy, sz = p_h[2], p_h[1], -p_h[0]
                if sx > 0.05 and abs(sy / sx) < 1.2 and abs(sz / sx) < 0.8:
                    dets.append((math.atan(sy / sx) + rng.normal(0, 1e-3),
                                 math.atan(sz / sx) + rng.normal(0, 1e-3)))
            rng.shuffle(dets)
            frames.append((t + 0.03, t, dets))
        if frames and frames[0][0] <= t + 1e-9:
            _, tc, dets = frames.pop(0)
            counter += 1
            s.setReal([vr["frame.t_capture"]], [tc])
            for i in range(8):
                ok = i < len(dets)
                s.setBoolean([vr[f"det{i}.valid"], vr[f"det{i}.rate_valid"]], [ok, False])
                if ok:
                    s.setReal([vr[f"det{i}.azimuth"], vr[f"det{i}.depression"]], list(dets[i]))
            s.setInteger([vr["frame.counter"]], [counter])
        if t >= 4.0:
            s.setBoolean([vr["autonomy.enable"]], [True])
        q = quat_of(r_ib)
        s.setReal([vr[f"imu.specific_force.{a}"] for a in "xyz"] + [vr[f"imu.gyro.{a}"] for a in "xyz"]
                  + [vr["attitude.qw"], vr["attitude.qx"], vr["attitude.qy"], vr["attitude.qz"]],
                  list(f_b + NOISE * rng.normal(0, 0.02, 3)) + list(gyro + NOISE * rng.normal(0, 0.002, 3)) + list(q))
        s.doStep(t, h)
        cmd = s.getReal(cmd_vr)
        mode = s.getInteger([vr["command.mode"]])[0]
        if DEBUG and abs(t / 0.5 - round(t / 0.5)) < 1e-6:
            est = s.getReal([vr["estimate.x"], vr["estimate.y"], vr["estimate.z"]])
            d, r_id = ship.pose(t)
            truth = r_ib.T @ (d - veh.p)
            print(f"t={t:.2f} phase={s.getInteger([vr['phase']])[0]} mode={mode} "
                  f"est={np.round(est, 3)} truth={np.round(truth, 3)} cmd={np.round(cmd, 3)} "
                  f"dets={len(dets) if 'dets' in dir() else '-'}", file=sys.stderr)
        for _ in range(5):
            f_b, gyro, r_ib = veh.step(dt, mode, cmd)
            t += dt
            d, r_id = ship.pose(t)
            gear = veh.p + r_ib @ np.array([0, 0, 0.10])
            g_d = r_id.T @ (gear - d)
            if g_d[2] >= 0.0:
                dv = 0.01
                d2, r2 = ship.pose(t + dv)
                deck_v = (d2 - d) / dv
                v_rel = r_id.T @ (veh.v - deck_v)
                z_h, z_d = r_ib[:, 2], r_id[:, 2]
                tilt = math.degrees(math.acos(max(-1, min(1, float(z_h @ z_d)))))
                miss = float(np.linalg.norm((r_id.T @ (veh.p - d))[:2]))
                safe = (abs(v_rel[2]) <= 0.5 and math.hypot(v_rel[0], v_rel[1]) <= 0.3
                        and miss <= 0.10 and tilt <= 10.0)
                result = {"outcome": "landed", "t": t, "v_rel": list(v_rel), "miss": miss,
                          "tilt_deg": tilt, "safe": safe,
                          "phase": s.getInteger([vr["phase"]])[0]}
                break
        if result["outcome"] == "landed":
            break
    s.terminate()
    s.freeInstance()
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
