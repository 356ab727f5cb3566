"""A pymavlink ground station for tests/mavlink.rs.

Usage: mav_gcs.py URL PASSPHRASE. With signing (key SHA-256(PASSPHRASE)): enables autonomy,
resets the estimator, aborts, sends an unsupported command (MAV_CMD_NAV_LAND), disables autonomy,
then sends three command ids outside the common dialect (42000, 0, 65535), each waiting for its
COMMAND_ACK; meanwhile reads telemetry. Prints one JSON line per ACK, and a summary line of
the telemetry it decoded.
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
    url, phrase = sys.argv[1], sys.argv[2]
    key = hashlib.sha256(phrase.encode()).digest()
    c = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    c.setup_signing(key, sign_outgoing=True, link_id=4)
    seen = {"LANDING_TARGET": 0, "DEBUG_FLOAT_ARRAY": 0, "STATUSTEXT": 0, "HEARTBEAT": 0}
    last = {}
    texts = []

    def pump(until):
        while time.monotonic() < until:
            m = c.recv_match(blocking=True, timeout=0.02)
            if m is None:
                continue
            t = m.get_type()
            if t in seen:
                seen[t] += 1
            if t == "LANDING_TARGET":
                last["lt"] = [m.x, m.y, m.z, m.frame, m.position_valid]
            elif t == "DEBUG_FLOAT_ARRAY":
                last["est"] = [m.name, m.array_id, list(m.data[:24])]
            elif t == "STATUSTEXT":
                texts.append(m.text)
            elif t == "COMMAND_ACK":
                return m
        return None

    # Say hello first so a udpin peer learns our address.
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    pump(time.monotonic() + 0.5)
    for command, p1 in [(31010, 1), (31011, 0), (31012, 0), (21, 0), (31010, 0),
                        (42000, 0), (0, 0), (65535, 0)]:
        ack = None
        for _ in range(5):
            c.mav.command_long_send(1, 191, command, 0, p1, 0, 0, 0, 0, 0, 0)
            ack = pump(time.monotonic() + 0.3)
            if ack is not None:
                break
        print(json.dumps({"ack": None if ack is None else [ack.command, ack.result]}), flush=True)
    pump(time.monotonic() + 0.3)
    print(json.dumps({"seen": seen, "last": last, "texts": texts}), flush=True)


if __name__ == "__main__":
    main()
