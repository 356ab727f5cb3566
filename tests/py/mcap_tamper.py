"""Copies a deckland flight log with the Python `mcap` package, changing one field of one
message: the replay test checks that `deckland replay` finds the change.

Usage: mcap_tamper.py IN.mcap OUT.mcap TOPIC INDEX FIELD DELTA. Adds DELTA to FIELD of the
INDEX-th message on TOPIC (0-based), keeps every other message as it is, in file order.
"""
import json
import sys

from mcap.reader import make_reader
from mcap.writer import Writer


def main():
    src, dst, topic, index, field, delta = sys.argv[1:7]
    index, delta = int(index), float(delta)
    seen, changed = 0, None
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id])
            data = message.data
            if channel.topic == topic:
                if seen == index:
                    body = json.loads(data)
                    body[field] = body[field] + delta
                    changed = body[field]
                    data = json.dumps(body).encode()
                seen += 1
            w.add_message(channels[channel.id], message.log_time, data, message.publish_time,
                          message.sequence)
        w.finish()
    print(json.dumps({"messages_on_topic": seen, "changed_to": changed}))


if __name__ == "__main__":
    main()
