"""A pymavlink ground station for the end-to-end landing (tests/sitl.rs).

Usage: mav_gcs_fly.py URL TIMEOUT_S [PASSPHRASE]. Says hello, waits for the onboard application to
report the tracking phase (STATUSTEXT), sends a command id outside the common dialect (42000, until
acknowledged), waits 1 s, enables autonomy (until acknowledged), then
listens until the landed phase (or 3 s after touchdown) or the timeout. Prints one JSON summary line.
"""
import hashlib
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink


def main():
    url, timeout = sys.argv[1], float(sys.argv[2])
    c = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    if len(sys.argv) > 3:
        c.setup_signing(hashlib.sha256(sys.argv[3].encode()).digest(), sign_outgoing=True, link_id=4)
    end = time.monotonic() + timeout
    texts, acks, targets = [], [], 0
    tracking_at = enabled = unknown_acked = None
    next_hb = next_unknown = 0.0
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_hb:
            next_hb = now + 0.5
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        if tracking_at is not None and unknown_acked is None and now > next_unknown:
            c.mav.command_long_send(1, 191, 42000, 0, 0, 0, 0, 0, 0, 0, 0)
            next_unknown = now + 0.3
        if tracking_at is not None and enabled is None and now > tracking_at + 1.0:
            c.mav.command_long_send(1, 191, 31010, 0, 1, 0, 0, 0, 0, 0, 0)
            tracking_at = now  # retry each second until acknowledged
        m = c.recv_match(blocking=True, timeout=0.05)
        if m is None:
            continue
        t = m.get_type()
        if t == "STATUSTEXT":
            texts.append(m.text)
            if "-> tracking" in m.text and tracking_at is None:
                tracking_at = now
            if "-> landed" in m.text:
                break
            if "-> touchdown" in m.text:
                end = min(end, now + 3.0)
        elif t == "COMMAND_ACK":
            acks.append([m.command, m.result])
            if m.command == 31010 and m.result == 0:
                enabled = now
            if m.command == 42000:
                unknown_acked = now
        elif t == "LANDING_TARGET":
            targets += 1
    print(json.dumps({"texts": texts, "acks": acks, "landing_targets": targets,
                      "enabled": enabled is not None}), flush=True)


if __name__ == "__main__":
    main()
