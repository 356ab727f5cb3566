"""pymavlink signing peer for tests/mavlink.rs.

Usage: mav_signing.py URL PASSPHRASE. Sends COMMAND_LONGs to the Rust side: two signed with the
key SHA-256(PASSPHRASE), one unsigned, one signed with a wrong key, one more signed; then
listens 1 s and prints a JSON line per message received with whether it was signed and
accepted by pymavlink's signature check.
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
    mav = c.mav

    def cmd(p1):
        mav.command_long_send(1, 191, 31010, 0, p1, 0, 0, 0, 0, 0, 0)

    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 7
    mav.signing.timestamp = 0
    c.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None, initial_timestamp=None, link_id=7)
    cmd(1)
    time.sleep(0.02)
    cmd(2)
    time.sleep(0.02)
    mav.signing.sign_outgoing = False
    cmd(3)  # unsigned
    time.sleep(0.02)
    mav.signing.secret_key = hashlib.sha256(b"wrong").digest()
    mav.signing.sign_outgoing = True
    cmd(4)  # wrong key
    time.sleep(0.02)
    mav.signing.secret_key = key
    cmd(5)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        m = c.recv_match(blocking=True, timeout=0.05)
        if m is None or m.get_type() == "BAD_DATA":
            continue
        print(json.dumps({"type": m.get_type(), "signed": bool(m.get_signed())}), flush=True)


if __name__ == "__main__":
    main()
