"""A hostile zenoh client: during a psi run, publishes garbage on the graph's stream keys and
pool result keys, and queries its pool job keys.

Usage: zenoh_hostile.py ENDPOINT[,ENDPOINT…] KEY_PREFIX SECONDS [CONFIG.json5]

KEY_PREFIX is `<namespace>/<graph>`. For SECONDS (at most 3000 samples), on every key under
the prefix that it sees (discovered with `get` on liveliness tokens and on `**`), plus the
stream keys given by the graph's naming rule, it sends, round after round:
  - random bytes as attachment and payload;
  - a PSIB batch whose lengths run past its payload;
  - a well-formed PSI1 header of another stream, and one of the right stream with a wrong
    schema, and one with a seq of 2^63;
  - `delete`s, with random attachments and with a forged end-of-stream;
  - results on `_psi/results/<pool>/<id>` for jobs it was never leased;
and `get`s on `_psi/jobs/**`. It prints a JSON summary: samples sent, queries, replies, and
jobs it was handed. With a config file (authentication), it uses it to open its session; if
the session cannot open or reaches no peer, it says so (`"connected": false`).
"""
import json
import os
import random
import struct
import sys
import time

import zenoh

connect, prefix, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
config_file = sys.argv[4] if len(sys.argv) > 4 else None

if config_file:
    conf = zenoh.Config.from_file(config_file)
else:
    conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("listen/endpoints", "[]")
conf.insert_json5("connect/endpoints", json.dumps(connect.split(",")))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")

summary = {"connected": False, "samples": 0, "queries": 0, "replies": 0, "jobs": 0}
try:
    session = zenoh.open(conf)
except Exception as e:  # noqa: BLE001 - any failure to join is the point of the auth case
    summary["error"] = str(e)
    print(json.dumps(summary))
    sys.exit(0)

rng = random.Random(7)


def psi1(stream, seq, schema, encoding="json", extension=b""):
    fields = (
        struct.pack("<H", len(stream)) + stream.encode()
        + struct.pack("<QQ", seq, 0)
        + struct.pack("<H", len(schema)) + schema.encode()
        + struct.pack("<B", len(encoding)) + encoding.encode()
        + extension
    )
    return b"PSI1" + struct.pack("<I", len(fields)) + fields


def keys():
    """Stream keys and pool keys seen under the prefix."""
    found = set()
    for r in session.liveliness().get(prefix + "/_psi/**", timeout=1.0):
        if r.ok is not None:
            k = str(r.ok.key_expr)
            parts = k[len(prefix) + 1:].split("/")
            # _psi/ready/<consumer>/<input>/<producer>/<output>: the stream key.
            if len(parts) == 6 and parts[1] == "ready":
                found.add(f"{prefix}/{parts[4]}/{parts[5]}")
            # _psi/worker/<pool>/<id>: the pool's result key.
            if len(parts) == 4 and parts[1] == "worker":
                found.add(f"{prefix}/_psi/results/{parts[2]}/{parts[3]}")
    return sorted(found)


deadline = time.time() + seconds
targets = []
while time.time() < deadline and summary["samples"] < 3000:
    if not targets or rng.random() < 0.05:
        targets = keys() or targets
    if targets:
        summary["connected"] = True
    for key in targets:
        stream = "/".join(key.split("/")[-2:])
        garbage = [
            (os.urandom(rng.randint(0, 64)), os.urandom(rng.randint(0, 64))),
            (b"x" * 8, b"PSIB" + struct.pack("<I", 3) ),
            (b"\xff\xff\xff\x7f" + b"abc", b"PSIB" + struct.pack("<I", 1)),
            (b"{}", psi1("intruder/out", 0, "psi.msgs.EpisodeInfo")),
            (b"{}", psi1(stream, 0, "psi.msgs.NotThis")),
            (b"{}", psi1(stream, 2**63, "psi.RawBytes", "x-psi-raw")),
            (b"", bytes([0]) + os.urandom(19)),  # a pool result for a job never leased
            (b"", bytes([1]) + struct.pack("<QIQ", 0, 1, 12345)),
        ]
        for payload, attachment in garbage:
            session.put(key, payload, attachment=attachment)
            summary["samples"] += 1
        session.delete(key, attachment=os.urandom(20))
        session.delete(key, attachment=b"PSIE" + struct.pack("<QQQ", 0, 2**64 - 1, 99))
        summary["samples"] += 2
    summary["queries"] += 1
    for r in session.get(prefix + "/_psi/jobs/**", timeout=0.3):
        if r.ok is not None:
            summary["replies"] += 1
            att = r.ok.attachment
            if att is not None and att.to_bytes()[:3] == b"JOB":
                summary["jobs"] += 1
    time.sleep(0.05)
session.close()
print(json.dumps(summary))
