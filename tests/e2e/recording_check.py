#!/usr/bin/env python3
"""Reads a `layerguard record` file with readers we did not write and checks what they see.

    recording_check.py FILE.mcap [--truncated]

- The Python `mcap` package reads the file (its summary and index; with --truncated, a file
  a killed recorder left, linearly, up to its end).
- `mcap-ros2-support` decodes every ROS 2 channel from the schema the file carries.
- `rosbags` decodes the same bytes again with its own copy of the ROS 2 Humble types, so the
  schemas and encoders must agree with ROS's real definitions, not only with each other.

Then the geometry: the clouds are in metres in the `workpiece` frame, each defect marker
lies inside the segmented cloud's extent, the TCP poses match the TF frames.

Prints one JSON object of counts; exits 1 with the reason on the first failed check.
tests/e2e/recording.rs runs it.
"""

import json
import sys
from collections import Counter

import numpy as np
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore


def fail(why):
    print(f"check failed: {why}", file=sys.stderr)
    sys.exit(1)


def cloud_xyz(msg):
    names = [f.name for f in msg.fields]
    if names != ["x", "y", "z"] or msg.point_step != 12 or msg.is_bigendian:
        fail(f"unexpected cloud layout {names}, step {msg.point_step}")
    data = np.frombuffer(bytes(msg.data), dtype="<f4")
    if data.size != msg.width * msg.height * 3:
        fail(f"cloud of {msg.width} points holds {data.size} floats")
    return data.reshape(-1, 3)


def main():
    path = sys.argv[1]
    truncated = "--truncated" in sys.argv[2:]
    store = get_typestore(Stores.ROS2_HUMBLE)
    ros2 = DecoderFactory()
    decoders = {}
    topics = Counter()
    own = Counter()
    segmented, markers, poses, tfs, reports = [], [], [], [], []
    with open(path, "rb") as f:
        if truncated:
            reader = NonSeekingReader(f, validate_crcs=True)
            messages = []
            try:
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    messages.append((schema, channel, message))
            except Exception as e:  # the end of a cut file: what came before it is kept
                print(f"read up to the cut: {type(e).__name__}: {e}", file=sys.stderr)
        else:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes:
                fail("no summary or chunk index in a finished recording")
            messages = list(reader.iter_messages(log_time_order=False))
    for schema, channel, message in messages:
        topics[channel.topic] += 1
        if channel.message_encoding == "layerguard-wire":
            own[channel.topic] += 1
            continue
        if channel.message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
            fail(f"channel {channel.topic}: {channel.message_encoding} / {schema}")
        key = schema.id
        if key not in decoders:
            decoders[key] = ros2.decoder_for("cdr", schema)
        msg = decoders[key](message.data)
        # The same bytes through rosbags' own Humble definitions.
        other = store.deserialize_cdr(bytes(message.data), schema.name)
        t = schema.name
        if t == "sensor_msgs/msg/PointCloud2":
            a, b = cloud_xyz(msg), cloud_xyz(other)
            if not np.array_equal(a, b, equal_nan=True):
                fail("mcap-ros2 and rosbags read different points")
            if msg.header.frame_id != "workpiece":
                fail(f"cloud in frame {msg.header.frame_id}")
            if channel.topic.endswith("/cloud/segmented"):
                segmented.append(a)
        elif t == "visualization_msgs/msg/MarkerArray":
            if len(msg.markers) != len(other.markers):
                fail("marker counts differ between the readers")
            for m, o in zip(msg.markers, other.markers):
                if (m.id, m.type, m.text) != (o.id, o.type, o.text):
                    fail(f"marker {m.id} reads differently: {o.id} {o.type} {o.text!r}")
                markers.append(m)
        elif t == "geometry_msgs/msg/PoseStamped":
            p = msg.pose.position
            if (p.x, p.y, p.z) != (other.pose.position.x, other.pose.position.y,
                                   other.pose.position.z):
                fail("pose reads differently")
            poses.append((msg.header.stamp.sec, msg.header.stamp.nanosec, p.x, p.y, p.z))
        elif t == "tf2_msgs/msg/TFMessage":
            for tr in msg.transforms:
                if (tr.header.frame_id, tr.child_frame_id) != ("workpiece", "tcp"):
                    fail(f"transform {tr.header.frame_id} -> {tr.child_frame_id}")
                v = tr.transform.translation
                tfs.append((tr.header.stamp.sec, tr.header.stamp.nanosec, v.x, v.y, v.z))
        elif t == "std_msgs/msg/String":
            if msg.data != other.data:
                fail("string reads differently")
            doc = json.loads(msg.data)
            if channel.topic.endswith("/defects/report"):
                reports.append(doc)
        else:
            fail(f"unexpected type {t}")

    if not truncated:
        for need in ("cloud/segmented", "cloud/workpiece", "defects/markers", "defects/report",
                     "robot/tcp", "alerts"):
            if not any(k.startswith("/layerguard/") and k.endswith(need) for k in topics):
                fail(f"no ROS channel for {need}: {sorted(topics)}")
        if "/tf" not in topics:
            fail("no /tf")
        if poses != tfs:
            fail("the TCP poses and the TF frames disagree")
    if segmented:
        allpts = np.concatenate(segmented)
        lo, hi = allpts.min(axis=0), allpts.max(axis=0)
        # Metres: a DED part is centimetres, not tens of metres (millimetres left unconverted).
        if np.abs(allpts).max() > 2.0:
            fail(f"cloud extent {lo} .. {hi} is not in metres")
        for m in markers:
            if m.type != 1:
                continue
            c = m.pose.position
            if not all(lo[i] - 1e-3 <= v <= hi[i] + 1e-3 for i, v in enumerate((c.x, c.y, c.z))):
                fail(f"marker {m.id} at {c} is outside the cloud {lo} .. {hi}")
    regions = sum(len(r["regions"]) for r in reports)
    if not truncated and sum(1 for m in markers if m.type == 1) != regions:
        fail(f"{regions} regions reported, box markers differ")
    print(json.dumps({
        "messages": len(messages),
        "own": sum(own.values()),
        "own_topics": sorted(own),
        "ros_topics": sorted(k for k in topics if k not in own),
        "segmented_clouds": len(segmented),
        "markers": len(markers),
        "poses": len(poses),
        "reports": len(reports),
        "classes": [r["class"] for r in reports],
    }))


if __name__ == "__main__":
    main()
