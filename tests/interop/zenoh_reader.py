"""Plays a node of a psi graph from Python, with the eclipse-zenoh client only.

Usage: zenoh_reader.py LISTEN_ENDPOINT NAMESPACE GRAPH PRODUCER OUTPUT CONSUMER INPUT... EXPECTED

Subscribes to <ns>/<graph>/<producer>/<output>, announces itself as the graph's consumer node
through psi's readiness tokens (so the producer waits for it), reads every sample until the
stream's end (a delete), checks each psi header (the attachment; a "PSIB" attachment marks a
batch of messages in one sample) and JSON body, withdraws its
tokens, and prints a JSON summary. Exit code 0 only if EXPECTED messages arrived in order.
"""
import json
import sys
import threading
import time

import zenoh

listen, ns, graph, producer, output = sys.argv[1:6]
inputs = sys.argv[6:-1]
consumer, inputs = inputs[0], inputs[1:]
expected = int(sys.argv[-1])

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("listen/endpoints", json.dumps([listen]))
conf.insert_json5("connect/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
session = zenoh.open(conf)

key = f"{ns}/{graph}/{producer}/{output}"
received = []
problems = []
batches = []
ended = threading.Event()


def messages(att, payload):
    """(header, body) of each psi message in a sample: one, or a batch ("PSIB")."""
    if att[:4] == b"PSI1":
        return [(att, payload)]
    if att[:4] != b"PSIB":
        return None
    # batch: count u32 in the attachment; payload = (u32 len, header, u32 len, body)...
    count = int.from_bytes(att[4:8], "little")
    out, at = [], 0
    while at < len(payload):
        n = int.from_bytes(payload[at:at + 4], "little")
        header = payload[at + 4:at + 4 + n]
        at += 4 + n
        m = int.from_bytes(payload[at:at + 4], "little")
        out.append((header, payload[at + 4:at + 4 + m]))
        at += 4 + m
    return out if len(out) == count else None


def on_sample(sample):
    if sample.kind == zenoh.SampleKind.DELETE:
        ended.set()
        return
    att = sample.attachment.to_bytes() if sample.attachment is not None else b""
    msgs = messages(att, sample.payload.to_bytes())
    if msgs is None:
        problems.append("sample without a psi header")
        return
    if att[:4] == b"PSIB":
        batches.append(len(msgs))
    for header, payload in msgs:
        # header: magic, header_len u32, stream_len u16, stream, seq u64, ...
        stream_len = int.from_bytes(header[8:10], "little")
        stream = header[10:10 + stream_len].decode()
        seq = int.from_bytes(header[10 + stream_len:18 + stream_len], "little")
        body = json.loads(payload)
        received.append({"stream": stream, "seq": seq, "episode": body["episode"], "frames": len(body["positions"])})


sub = session.declare_subscriber(key, on_sample)
tokens = [
    session.liveliness().declare_token(f"{ns}/{graph}/_psi/ready/{consumer}/{i}/{producer}/{output}")
    for i in inputs
]
tokens.append(session.liveliness().declare_token(f"{ns}/{graph}/_psi/alive/{consumer}"))
print("ready", flush=True)
ok = ended.wait(timeout=60)
for t in tokens:
    t.undeclare()
time.sleep(0.2)
sub.undeclare()
session.close()
summary = {"ended": ok, "received": received, "problems": problems, "batches": batches}
print(json.dumps(summary))
in_order = [r["seq"] for r in received] == list(range(expected))
sys.exit(0 if ok and in_order and not problems else 1)
