"""Read a psi recording with the official Python `mcap` reader and decode every message.

Usage: mcap_reader.py FILE.mcap
Prints one JSON line: per topic the schema, encodings, message count (counted while
decoding) and the count the file's summary states.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

path = sys.argv[1]
protobuf = DecoderFactory()
decoders = {}
out = {}
with open(path, "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    stated = dict(summary.statistics.channel_message_counts) if summary and summary.statistics else {}
    for schema, channel, message in reader.iter_messages():
        t = out.setdefault(channel.topic, {
            "schema": schema.name if schema else "",
            "schema_encoding": schema.encoding if schema else "",
            "message_encoding": channel.message_encoding,
            "count": 0,
            "stated": stated.get(channel.id),
            "stream": channel.metadata.get("psi.stream"),
        })
        if channel.message_encoding == "json":
            body = json.loads(message.data)
            required = json.loads(schema.data).get("required", [])
            missing = [k for k in required if k not in body]
            assert not missing, f"{channel.topic}: message lacks {missing}"
        elif channel.message_encoding == "protobuf":
            if channel.id not in decoders:
                decoders[channel.id] = protobuf.decoder_for("protobuf", schema)
            decoded = decoders[channel.id](message.data)
            if schema.name == "foxglove.RawImage":
                assert len(decoded.data) == decoded.step * decoded.height, "image size"
                t["image"] = [decoded.width, decoded.height, decoded.encoding]
        else:
            raise SystemExit(f"{channel.topic}: unexpected encoding {channel.message_encoding}")
        t["count"] += 1
print(json.dumps({"topics": out}))
