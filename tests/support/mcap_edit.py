"""Rewrite a recorded MCAP file with its ``hapticalign.session`` metadata changed, with the outside
mcap library (reader and writer): schemas, channels and messages copied as they are. For tests of
what replay does with a file that says it belongs elsewhere (another station, another session)."""
import json

from mcap.reader import make_reader
from mcap.writer import Writer

SESSION_METADATA = "hapticalign.session"


def with_session_metadata(src, dst, **changes) -> None:
    """Copy ``src`` to ``dst`` with the session metadata keys in ``changes`` replaced (JSON-encoded,
    as the recorder writes them)."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = list(reader.iter_messages())
    meta = metadata.setdefault(SESSION_METADATA, {})
    for key, value in changes.items():
        meta[key] = json.dumps(value)
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start(profile=header.profile, library=header.library)
        for name, m in metadata.items():
            w.add_metadata(name, m)
        schemas, channels = {}, {}
        for schema, channel, message in messages:
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(name=schema.name, encoding=schema.encoding, data=schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(topic=channel.topic, message_encoding=channel.message_encoding,
                                                          schema_id=schemas.get(getattr(schema, "id", None), 0),
                                                          metadata=dict(channel.metadata))
            w.add_message(channel_id=channels[channel.id], log_time=message.log_time, data=message.data,
                          publish_time=message.publish_time, sequence=message.sequence)
        w.finish()
