#!/usr/bin/env python3
"""An outsider on the cell's bus: the Python eclipse-zenoh client, not our code.

    outsider.py ENDPOINT [--ca CA --cert PEM --key KEY] ACTION...

ACTION is `put KEY HEX` (the payload as hex, repeated every 100 ms while the session is
held) or `token KEY` (a liveliness token). Prints `opened` when the session opened, then
holds it --hold seconds; prints `refused: <error>` and exits 3 when the router would not
have it. tests/e2e/bus_security.rs runs it.
"""

import argparse
import json
import sys
import time

import zenoh


def config(a):
    c = {
        "mode": "client",
        "connect": {"endpoints": [a.endpoint], "timeout_ms": 3000, "exit_on_failure": True},
        "scouting": {"multicast": {"enabled": False}},
    }
    tls = {}
    if a.ca:
        tls["root_ca_certificate"] = a.ca
    if a.cert:
        tls.update(connect_certificate=a.cert, connect_private_key=a.key, enable_mtls=True)
    if tls:
        c["transport"] = {"link": {"tls": tls}}
    return zenoh.Config.from_json5(json.dumps(c))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("endpoint")
    ap.add_argument("--ca")
    ap.add_argument("--cert")
    ap.add_argument("--key")
    ap.add_argument("--hold", type=float, default=2.0)
    ap.add_argument("action", nargs="+")
    a = ap.parse_args()
    try:
        session = zenoh.open(config(a))
    except Exception as e:  # zenoh raises its ZError; any failure to open is a refusal
        print(f"refused: {e}", flush=True)
        return 3
    print("opened", flush=True)
    kind, key = a.action[0], a.action[1]
    keep = []
    if kind == "token":
        keep.append(session.liveliness().declare_token(key))
        time.sleep(a.hold)
    elif kind == "put":
        payload = bytes.fromhex(a.action[2])
        end = time.monotonic() + a.hold
        while time.monotonic() < end:
            session.put(key, payload)
            time.sleep(0.1)
    else:
        print(f"unknown action {kind}", file=sys.stderr)
        return 2
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
