"""A scripted PX4-like autopilot in pymavlink, the independent peer of tests/mavlink.rs.

Usage: mav_autopilot.py URL N_IMU LISTEN_S. Sends a heartbeat (armed, OFFBOARD), an attitude
quaternion and N_IMU HIGHRES_IMU samples at 200 Hz whose values are a function of their index
(the Rust test checks them), then for LISTEN_S seconds prints one JSON line for every
SET_ATTITUDE_TARGET, COMMAND_LONG, HEARTBEAT and TIMESYNC it decodes.
"""
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink


def main():
    url, n, listen_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
    mav = c.mav
    mav.heartbeat_send(
        M.MAV_TYPE_QUADROTOR,
        M.MAV_AUTOPILOT_PX4,
        M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        6 << 16,
        M.MAV_STATE_ACTIVE,
    )
    mav.attitude_quaternion_send(0, 0.9950041652780258, 0.0, 0.0, 0.09983341664682815, 0, 0, 0)
    t0 = time.monotonic()
    for k in range(n):
        mav.highres_imu_send(
            1_000_000 + 5000 * k,
            0.01 * k,
            -0.02 * k,
            -9.81 + 0.001 * k,
            0.001 * k,
            -0.002 * k,
            0.003 * k,
            0, 0, 0, 0, 0, 0, 0,
            0x3F,
        )
        time.sleep(max(0.0, t0 + 0.005 * (k + 1) - time.monotonic()))
    end = time.monotonic() + listen_s
    while time.monotonic() < end:
        m = c.recv_match(blocking=True, timeout=0.05)
        if m is None:
            continue
        t = m.get_type()
        if t == "SET_ATTITUDE_TARGET":
            out = {
                "type": t,
                "time_boot_ms": m.time_boot_ms,
                "q": list(m.q),
                "thrust": m.thrust,
                "type_mask": m.type_mask,
                "target_system": m.target_system,
                "target_component": m.target_component,
            }
        elif t == "COMMAND_LONG":
            out = {"type": t, "command": m.command, "param1": m.param1, "param2": m.param2}
        elif t == "HEARTBEAT":
            out = {"type": t, "mavtype": m.type, "src": m.get_srcSystem(), "comp": m.get_srcComponent()}
        elif t == "TIMESYNC":
            out = {"type": t, "tc1": m.tc1, "ts1": m.ts1}
            if m.tc1 == 0:
                # Answer as PX4 does: our clock (ns since "boot") in tc1, their ts1 back.
                mav.timesync_send(int((time.monotonic() - t0) * 1e9), m.ts1)
        else:
            continue
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
