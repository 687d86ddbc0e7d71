#!/usr/bin/env python3
"""A Foxglove WebSocket client that is not ours: the `websockets` package speaks the
WebSocket protocol, the channels' CDR is decoded from the schemas the server advertises
by `mcap-ros2-support` and again by `rosbags`' own ROS 2 Humble types.

    viewer_client.py ws://HOST:PORT SECONDS

Asks for the `foxglove.websocket.v1` subprotocol, reads serverInfo and advertise,
subscribes to every channel, and prints one JSON object: the advertised topics, and per
topic the messages received and what they hold. Exits 1 with the reason on a violation
of the protocol. tests/e2e/viewer.rs runs it.
"""

import json
import struct
import sys
import time

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore
from websockets.sync.client import connect


def fail(why):
    print(f"check failed: {why}", file=sys.stderr)
    sys.exit(1)


def main():
    url, seconds = sys.argv[1], float(sys.argv[2])
    store = get_typestore(Stores.ROS2_HUMBLE)
    factory = DecoderFactory()
    with connect(url, subprotocols=["foxglove.websocket.v1"], max_size=None,
                 open_timeout=10) as ws:
        if ws.subprotocol != "foxglove.websocket.v1":
            fail(f"server chose subprotocol {ws.subprotocol!r}")
        info = json.loads(ws.recv(timeout=10))
        if info.get("op") != "serverInfo":
            fail(f"first message is not serverInfo: {info}")
        adv = json.loads(ws.recv(timeout=10))
        if adv.get("op") != "advertise":
            fail(f"second message is not advertise: {adv}")
        channels = {c["id"]: c for c in adv["channels"]}
        decoders = {}
        for c in channels.values():
            if c["encoding"] != "cdr" or c["schemaEncoding"] != "ros2msg":
                fail(f"channel {c}")
            schema = Schema(id=c["id"], name=c["schemaName"], encoding="ros2msg",
                            data=c["schema"].encode())
            decoders[c["id"]] = factory.decoder_for("cdr", schema)
        # Subscription ids that differ from the channel ids, as a real client's may.
        subs = {100 + cid: cid for cid in channels}
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": s, "channelId": c} for s, c in subs.items()]}))
        ws.send(json.dumps({"op": "publish-nothing"}))
        got = {c["topic"]: {"messages": 0} for c in channels.values()}
        statuses = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = ws.recv(timeout=max(0.05, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                statuses.append(json.loads(frame))
                continue
            if frame[0] != 0x01:
                fail(f"binary opcode {frame[0]}")
            sub, stamp = struct.unpack_from("<IQ", frame, 1)
            if sub not in subs:
                fail(f"message for subscription {sub} never made")
            c = channels[subs[sub]]
            data = frame[13:]
            msg = decoders[c["id"]](data)
            other = store.deserialize_cdr(bytes(data), c["schemaName"])
            g = got[c["topic"]]
            g["messages"] += 1
            g["stamp_ns"] = stamp
            name = c["schemaName"]
            if name == "sensor_msgs/msg/PointCloud2":
                if (msg.width, msg.header.frame_id) != (other.width, other.header.frame_id):
                    fail("cloud reads differently")
                g["points"] = msg.width
                g["frame"] = msg.header.frame_id
                if msg.width:
                    xs = struct.unpack_from("<f", bytes(msg.data), 0)[0]
                    g["first_x_m"] = xs
            elif name == "visualization_msgs/msg/MarkerArray":
                if len(msg.markers) != len(other.markers):
                    fail("markers read differently")
                g["markers"] = len(msg.markers)
                g["texts"] = [m.text for m in msg.markers if m.type == 9]
            elif name == "geometry_msgs/msg/PoseStamped":
                g["z_m"] = msg.pose.position.z
                if msg.pose.position.z != other.pose.position.z:
                    fail("pose reads differently")
            elif name == "tf2_msgs/msg/TFMessage":
                g["child"] = msg.transforms[0].child_frame_id
            elif name == "std_msgs/msg/String":
                g["last"] = json.loads(msg.data)
        print(json.dumps({"topics": sorted(got), "got": got, "statuses": statuses,
                          "server": info.get("name")}))


if __name__ == "__main__":
    main()
