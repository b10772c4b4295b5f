"""Feeds a stream into a running psi graph from Python, with the eclipse-zenoh client only.

Usage: zenoh_feeder.py CONNECT_ENDPOINT NAMESPACE GRAPH NODE OUTPUT CONSUMER:INPUT[,…] EPISODES

Plays node NODE of the graph: announces it is alive, waits until every CONSUMER's INPUT is
subscribed (their readiness tokens), publishes EPISODES `psi.msgs.PositionTrack` messages (JSON
body, psi header as attachment), ends the stream with a delete (its attachment says what was
sent), and waits until the consumer
confirms the end (withdraws its token) before leaving.
"""
import json
import math
import struct
import sys
import time

import zenoh

connect, ns, graph, node, output, consumers, episodes = sys.argv[1:8]
episodes = int(episodes)

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("listen/endpoints", "[]")
conf.insert_json5("connect/endpoints", json.dumps([connect]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
session = zenoh.open(conf)

base = f"{ns}/{graph}"
alive = session.liveliness().declare_token(f"{base}/_psi/alive/{node}")
ready_keys = [f"{base}/_psi/ready/{c.replace(':', '/')}/{node}/{output}" for c in consumers.split(",")]


def ready(key):
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=0.5))


deadline = time.time() + 30
while not all(ready(k) for k in ready_keys):
    if time.time() > deadline:
        sys.exit("the consumer never subscribed")
    time.sleep(0.05)


def header(stream, seq, schema, encoding):
    s, sc, en = stream.encode(), schema.encode(), encoding.encode()
    fields = struct.pack("<H", len(s)) + s + struct.pack("<QQ", seq, time.time_ns()) + struct.pack("<H", len(sc)) + sc + struct.pack("<B", len(en)) + en
    return b"PSI1" + struct.pack("<I", len(fields)) + fields


pub = session.declare_publisher(f"{base}/{node}/{output}", congestion_control=zenoh.CongestionControl.BLOCK)
for e in range(episodes):
    n = 30
    truth = [[0.1 * math.sin(k / 5.0), 0.4, 0.05 + 0.002 * k] for k in range(n)]
    observed = [[p[0] + 0.003 * math.sin(7 * k + e), p[1] + 0.003 * math.cos(5 * k), p[2]] for k, p in enumerate(truth)]
    body = {"episode": e, "method": "observed", "stamps_s": [k / 30.0 for k in range(n)], "positions": observed, "truth": truth}
    pub.put(json.dumps(body).encode(), attachment=header(f"{node}/{output}", e, "psi.msgs.PositionTrack", "json"))
# End of stream: a delete whose attachment says what was sent ("PSIE", sent: u64 LE, last seq:
# u64 LE); a plain delete would be ignored.
pub.delete(attachment=b"PSIE" + struct.pack("<QQ", episodes, episodes - 1 if episodes else 2**64 - 1))

deadline = time.time() + 30
while any(ready(k) for k in ready_keys) and time.time() < deadline:
    time.sleep(0.05)
alive.undeclare()
pub.undeclare()
session.close()
print("fed", episodes)
