"""Reading a ``run.mcap`` back with the ``mcap`` library, also one cut short
by a crash or a SIGKILL (no summary, no footer).

The records are read in file order with mcap's streaming reader
(``mcap.reader.NonSeekingReader``, mcap/reader.py), which needs neither
the summary section nor the footer; a file that ends early ends its
records with ``mcap.exceptions.EndOfFile`` (mcap/data_stream.py), or,
when it was cut inside the chunk being written, with
``RecordLengthLimitExceeded``: the Foxglove SDK's writer opens a chunk
with an all-ones length and writes the true one when it ends the chunk (as
the file reads back), so an unfinished chunk's length is 2^64 - 1. Either
way every complete chunk before it has been read. Protobuf messages
(the Foxglove well-known schemas) are decoded with mcap-protobuf-support's
DecoderFactory, JSON ones with :func:`json.loads`.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded

# How a file cut short ends (the module docstring).
_CUT = (EndOfFile, RecordLengthLimitExceeded)


@dataclass
class McapContents:
    """What :func:`ReadMcap` read.

    Attributes:
        channels: {topic: dict(schema, schema_encoding, message_encoding,
            metadata)}.
        messages: {topic: [(log_time [ns], decoded message)]} in file order.
        metadata: {name: {key: value}} (the MCAP metadata records).
        complete: whether the footer was read (False: the file was cut).
    """

    channels: dict = field(default_factory=dict)
    messages: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    complete: bool = False


def IterMcap(path, topics=None):
    """Yields (topic, schema name, log time [ns], decoded message) of the
    MCAP file ``path`` in file order (only ``topics`` when given), then
    returns whether the file was complete (the generator's value)."""
    from mcap.reader import NonSeekingReader
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[factory])
        try:
            # File order: sorting by log time would read the whole file
            # first, and a cut file would give nothing.
            for schema, channel, message in reader.iter_messages(
                    log_time_order=False):
                if topics is not None and channel.topic not in topics:
                    continue
                decode = decoders.get(channel.id)
                if decode is None:
                    if channel.message_encoding == "json":
                        def decode(data):
                            return json.loads(data)
                    else:
                        decode = factory.decoder_for(
                            channel.message_encoding, schema)
                        if decode is None:
                            raise ValueError(
                                f"{path}: no decoder for {channel.topic} "
                                f"({channel.message_encoding})")
                    decoders[channel.id] = decode
                yield (channel.topic, schema.name if schema else "",
                       message.log_time, decode(message.data))
        except _CUT:
            return False
    return True


def ReadMcap(path, topics=None) -> McapContents:
    """The channels, messages and metadata of ``path`` (see
    :class:`McapContents`)."""
    from mcap.reader import NonSeekingReader
    from mcap.records import Channel, Metadata, Schema

    out = McapContents()
    schemas = {}
    with open(path, "rb") as f:
        try:
            for record in NonSeekingReader(f)._stream_reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel) and (
                        record.topic not in out.channels):
                    schema = schemas.get(record.schema_id)
                    out.channels[record.topic] = dict(
                        schema=schema.name if schema else "",
                        schema_encoding=schema.encoding if schema else "",
                        message_encoding=record.message_encoding,
                        metadata=dict(record.metadata))
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
        except _CUT:
            pass
    iterator = IterMcap(path, topics)
    while True:
        try:
            topic, _, log_time, message = next(iterator)
        except StopIteration as stop:
            out.complete = bool(stop.value)
            break
        out.messages.setdefault(topic, []).append((log_time, message))
    for topic in out.channels:
        if topics is None or topic in topics:
            out.messages.setdefault(topic, [])
    return out


def DecodeJpeg(data: bytes):
    """The (H, W, 3) RGB image of JPEG ``data`` (OpenCV)."""
    import cv2
    import numpy as np
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8),
                         cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("not a decodable JPEG")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def RunMcapPath(run_dir) -> Path:
    return Path(run_dir) / "run.mcap"
