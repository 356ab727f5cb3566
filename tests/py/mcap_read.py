"""Reads a deckland flight log with the independent Python `mcap` package (tests run this).

Usage: mcap_read.py LOG.mcap. Decodes every message as JSON, checks it against its channel's
JSON schema's required fields, and prints one JSON line: per topic the schema, message count and
first/last log time, the channels the summary declares, plus the total and any problems.
"""
import json
import sys

from mcap.reader import make_reader


def main():
    topics, problems, total = {}, [], 0
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            total += 1
            try:
                body = json.loads(message.data)
                required = json.loads(schema.data).get("required", [])
                missing = [k for k in required if k not in body]
                if missing or channel.message_encoding != "json" or schema.encoding != "jsonschema":
                    problems.append(f"{channel.topic}: missing {missing}")
            except Exception as e:  # noqa: BLE001 — a problem to report, not to raise
                problems.append(f"{channel.topic}: {e}")
            t = topics.setdefault(channel.topic, {"schema": schema.name, "count": 0,
                                                  "first_ns": message.log_time})
            t["count"] += 1
            t["last_ns"] = message.log_time
        summary = reader.get_summary()
        declared = sorted(c.topic for c in summary.channels.values()) if summary else []
    print(json.dumps({"total": total, "topics": topics, "declared": declared,
                      "problems": problems[:10]}))


if __name__ == "__main__":
    main()
