"""A stray zenoh client: issues `get` on `**` (and on psi's pool keys), and `delete` on `**`,
during a psi run.

Usage: zenoh_get_all.py CONNECT_ENDPOINT SECONDS

Connects to one endpoint (multicast scouting off), then for SECONDS (at most 400 queries)
asks every queryable in reach for everything and deletes everything, as a zenoh user exploring
(or cleaning up) a network might, and prints a JSON summary: queries sent, replies received, and how many of those were psi
pool jobs. A well-behaved psi run is not changed by any of it.
"""
import json
import sys
import time

import zenoh

connect, seconds = sys.argv[1], float(sys.argv[2])

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("listen/endpoints", "[]")
conf.insert_json5("connect/endpoints", json.dumps([connect]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
session = zenoh.open(conf)

queries = replies = jobs = 0
deadline = time.time() + seconds
while time.time() < deadline and queries < 400:
    for key in ("**", "**/_psi/jobs/**"):
        queries += 1
        for r in session.get(key, timeout=0.5):
            if r.ok is not None:
                replies += 1
                att = r.ok.attachment
                if att is not None and att.to_bytes()[:3] in (b"JOB", b"PSI"):
                    jobs += 1
    session.delete("**")
    time.sleep(0.1)
session.close()
print(json.dumps({"queries": queries, "replies": replies, "jobs": jobs}))
