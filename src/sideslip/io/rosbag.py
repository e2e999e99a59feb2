"""ROS 2 bags: MCAP files (``mcap``) and rosbag2 SQLite bags (``rosbags``; a bag folder with
``metadata.yaml``, or its ``.db3`` file), extra ``logs``.

The message definitions are taken from the bag itself (MCAP schemas, the rosbag2
``message_definitions`` table), so vendor message types are read without a ROS install. The
mapping (:mod:`sideslip.io.mapping`, :class:`~.bus_mapping.RosField`) names, per channel, the
topic and the field path (``linear_acceleration.y``, ``twist.twist.linear.x``, ``speeds[2]``):

* **Units**: REP 103 states SI units for ROS messages, so a field's unit defaults to the
  channel's SI unit; a mapping ``unit`` says otherwise (a vendor field in km/h or degrees).
* **Axes**: REP 103 ``base_link`` axes (x forward, y left, z up) are ISO 8855's; a field in
  FRD axes (``frame = "frd"``) has its y and z quantities sign-flipped (:mod:`.bus_mapping`).
* **Time stamps**: by default each message's ``header.stamp`` where the message type has a
  header (the time of the measurement), else the time the recorder received it (the bag's log
  time); ``stamp = "log"`` (per channel or in ``[log]``) takes the receive time for all. The
  notes say which each topic got. Messages are ordered by the chosen stamp. ``t_s`` = 0 at the
  first stamp of any mapped topic; ``meta.extra["time_origin_ns"]`` is that stamp in ns.
* **Decoding**: MCAP records are read with ``mcap``; their CDR data are decoded with the
  definitions of the file's schemas by rosbags' generated deserialisers (mcap-ros2-support's
  decoder where rosbags is missing: 2-3 × slower).
* **Time base**: the signals are brought onto one grid by
  :func:`sideslip.io.common.finish_streams` (anti-aliased where faster than the grid, linear
  interpolation; per-signal rates in the notes and in ``meta.extra["signal_rates_hz"]``).

A topic or field that does not exist (the error lists what exists), a bag without message
definitions, a truncated bag (an MCAP file without its closing magic; a SQLite bag that holds
fewer messages of a topic than its metadata say): one :class:`ReaderError` line.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MappingError, ReaderError
from ..signals.recording import Recording
from .bus_mapping import RosField
from .common import finish_streams
from .mapping import ColumnMapping, _close, as_mapping

ROS_SUFFIXES = (".mcap", ".db3")
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: What a reader yields: (topic, message type, log time in ns, decoded message).
Message = tuple[str, str, int, Any]


def is_rosbag2_dir(p: Path) -> bool:
    """A rosbag2 bag folder: ``metadata.yaml`` beside its storage files."""
    return p.is_dir() and (p / "metadata.yaml").is_file()


def fields_of(obj: Any) -> list[str]:
    """The field names of a decoded message (mcap-ros2 objects, rosbags dataclasses)."""
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj) if not f.name.startswith("__")]
    slots = getattr(type(obj), "__slots__", None)
    if slots:
        return [s for s in slots if not s.startswith("_")]
    return [k for k in vars(obj) if not k.startswith("_")] if hasattr(obj, "__dict__") else []


def _field_value(msg: Any, parts: tuple[str | int, ...]) -> Any:
    obj = msg
    for part in parts:
        obj = obj[part] if isinstance(part, int) else getattr(obj, part)
    return obj


def _check_field(p: Path, ch: str, topic: str, msgtype: str, spec: RosField, msg: Any) -> None:
    """The field path exists on a first message of the topic, and is a number; else the
    error lists what exists where the path broke off."""
    obj = msg
    done: list[str] = []
    for part in spec.parts():
        if isinstance(part, int):
            try:
                obj = obj[part]
            except (IndexError, TypeError, KeyError):
                size = len(obj) if hasattr(obj, "__len__") else "no"
                raise ReaderError(f"{p}: topic {topic} ({msgtype}): field {'.'.join(done)!r} (for "
                                  f"{ch}) has {size} elements, index [{part}] asked") from None
            done[-1] += f"[{part}]"
            continue
        have = fields_of(obj)
        if part not in have:
            at = f"{'.'.join(done)!r} has" if done else "the message has"
            close = _close(part, have, n=3)
            raise ReaderError(f"{p}: topic {topic} ({msgtype}) has no field {spec.field!r} (for "
                              f"{ch}): {at} no {part!r}"
                              + (f"; did you mean {' or '.join(map(repr, close))}?" if close else "")
                              + f" Its fields: {', '.join(have) or 'none'}")
        obj = getattr(obj, part)
        done.append(part)
    try:
        float(obj)
    except (TypeError, ValueError):
        raise ReaderError(f"{p}: topic {topic} ({msgtype}): field {spec.field!r} (for {ch}) is "
                          f"not a number ({type(obj).__name__}); map a numeric field") from None


def _header_ns(msg: Any) -> int | None:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None or not hasattr(stamp, "nanosec"):
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# ---------------------------------------------------------------------- bag access
def _mcap_messages(p: Path, topics: set[str]) -> tuple[dict[str, tuple[str, int | None]],
                                                       Iterator[Message], Callable[[], None]]:
    """``({topic: (type, message count or None)}, messages of topics, close)`` of an MCAP
    file."""
    try:
        from mcap.reader import make_reader
    except ImportError:
        raise ReaderError("reading MCAP bags needs the packages mcap and rosbags (or "
                          "mcap-ros2-support): pip install 'sideslip[logs]'") from None
    decode = _cdr_decoder()
    size = p.stat().st_size
    with p.open("rb") as f:
        head = f.read(8)
        f.seek(max(0, size - 8))
        tail = f.read(8)
    if head != MCAP_MAGIC:
        raise ReaderError(f"{p}: not an MCAP file (it starts with {head!r})")
    if tail != MCAP_MAGIC:
        raise ReaderError(f"{p}: the MCAP file does not end with its closing magic bytes: it is "
                          "truncated (a recorder that stopped cleanly writes them); copy it again "
                          "or recover it with `mcap recover`")
    f = p.open("rb")
    try:
        reader = make_reader(f)
        summary = reader.get_summary()
    except Exception as e:  # mcap raises assorted errors on corrupt files
        f.close()
        raise ReaderError(f"{p}: corrupt MCAP file: {type(e).__name__}: {e}") from None
    index: dict[str, tuple[str, int | None]] = {}
    if summary is None:
        f.close()
        raise ReaderError(f"{p}: the MCAP file has no summary section (its channels and counts); "
                          "rewrite it with `mcap recover`")
    else:
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, c in summary.channels.items():
            schema = summary.schemas.get(c.schema_id)
            if c.topic in topics and (schema is None or not schema.data.strip()):
                f.close()
                raise ReaderError(f"{p}: topic {c.topic} carries no message definition (schema "
                                  f"{schema.name if schema else 'none'!r} is empty): sideslip "
                                  "reads the types from the bag; record with a recorder that "
                                  "stores them (ros2 bag record -s mcap does)")
            index[c.topic] = (schema.name if schema else "?", counts.get(cid))

    wanted = {cid: (c.topic, sch) for cid, c in summary.channels.items()
              if c.topic in topics and (sch := summary.schemas.get(c.schema_id)) is not None}
    indexed = bool(summary.chunk_indexes) and all(ci.message_index_length > 0
                                                  for ci in summary.chunk_indexes)

    def messages() -> Iterator[Message]:
        try:
            if indexed:
                for cid, log_ns, data in _indexed_messages(f, summary.chunk_indexes, wanted):
                    topic, sch = wanted[cid]
                    yield topic, sch.name, log_ns, decode(sch, data)
                return
            for schema, channel, msg in reader.iter_messages(topics=sorted(topics),
                                                             log_time_order=False):
                if schema is None:  # refused above for the mapped topics
                    raise ReaderError(f"{p}: topic {channel.topic} has no schema")
                yield channel.topic, schema.name, msg.log_time, decode(schema, msg.data)
        except ReaderError:
            raise
        except Exception as e:
            raise ReaderError(f"{p}: cannot decode the MCAP messages (corrupt or truncated?): "
                              f"{type(e).__name__}: {e}") from None

    return index, messages(), f.close


#: An MCAP record's opcode (1 byte) and length (uint64) before its body; a Message body's
#: channel id (uint16), sequence (uint32), log and publish time (uint64 each) before its data.
_RECORD_HEAD, _MESSAGE_HEAD = 9, 22


def _indexed_messages(f: Any, chunk_indexes: Sequence[Any], wanted: dict[int, Any]
                      ) -> Iterator[tuple[int, int, bytes]]:
    """``(channel id, log time ns, CDR bytes)`` of the ``wanted`` channels' messages, chunk by
    chunk in file order, each channel's in its order in the chunk: only the chunks that hold a
    wanted channel are decompressed (mcap's own records and decompression), and only the
    wanted messages are sliced out of them, found by the chunk's message index (the format's
    own index: mcap's reader parses every record of a chunk, unmapped topics included)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream

    for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        ids = [cid for cid in ci.message_index_offsets if cid in wanted]
        if not ids:
            continue
        f.seek(ci.chunk_start_offset + _RECORD_HEAD)
        stream, size = get_chunk_data_stream(Chunk.read(ReadDataStream(f)), validate_crc=True)
        buf = stream.read(size)
        for cid in ids:
            f.seek(ci.message_index_offsets[cid])
            (length,) = struct.unpack("<Q", f.read(_RECORD_HEAD)[1:])
            body = f.read(length)
            (n_bytes,) = struct.unpack_from("<I", body, 2)
            entries = np.frombuffer(body, dtype="<u8", count=n_bytes // 8, offset=6).reshape(-1, 2)
            for at in np.sort(entries[:, 1]).tolist():
                (rec_len, _, _, log_ns) = struct.unpack_from("<QHIQ", buf, at + 1)
                yield cid, log_ns, buf[at + _RECORD_HEAD + _MESSAGE_HEAD:at + _RECORD_HEAD + rec_len]


def _cdr_decoder() -> Callable[[Any, bytes], Any]:
    """``decode(schema, data)``: a CDR message of an MCAP file decoded with the definition in
    its schema. rosbags' deserialisers (generated per type from the definition) where rosbags
    is installed, as it is with the ``logs`` extra: 2-3 × faster than mcap-ros2-support's
    interpreting decoder, which is the fallback (benchmarks/read_bag.py)."""
    try:
        from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
    except ImportError:
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
        decoders: dict[int, Callable[[bytes], Any]] = {}

        def decode_mcap_ros2(schema: Any, data: bytes) -> Any:
            if schema.id not in decoders:
                fn = factory.decoder_for("cdr", schema)
                assert fn is not None
                decoders[schema.id] = fn
            return decoders[schema.id](data)

        return decode_mcap_ros2
    store = get_typestore(Stores.EMPTY)
    known: set[str] = set()

    def decode(schema: Any, data: bytes) -> Any:
        if schema.name not in known:
            text = schema.data.decode()
            store.register(get_types_from_idl(text) if schema.encoding == "ros2idl"
                           else get_types_from_msg(text, schema.name))
            known.add(schema.name)
        return store.deserialize_cdr(data, schema.name)

    return decode


def _rosbags_messages(p: Path, topics: set[str]) -> tuple[dict[str, tuple[str, int | None]],
                                                          Iterator[Message], Callable[[], None]]:
    """The same for a rosbag2 bag (folder or ``.db3``), read with rosbags."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise ReaderError("reading rosbag2 SQLite bags needs the package rosbags: pip install "
                          "'sideslip[logs]'") from None
    reader = AnyReader([p])
    try:
        reader.open()
    except Exception as e:  # AnyReaderError, sqlite errors
        text = str(e)
        if "no type definitions" in text:
            raise ReaderError(f"{p}: the bag carries no message definitions: sideslip reads the "
                              "types from the bag (no ROS install is needed, or used); record it "
                              "with rosbag2 of ROS 2 Iron or later, or as MCAP") from None
        raise ReaderError(f"{p}: cannot open the rosbag2 bag (corrupt or truncated?): "
                          f"{type(e).__name__}: {text}") from None
    index: dict[str, tuple[str, int | None]] = {
        t: (info.msgtype or "?", info.msgcount) for t, info in reader.topics.items()}

    def messages() -> Iterator[Message]:
        try:
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, log_ns, raw in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, int(log_ns), reader.deserialize(raw, conn.msgtype)
        except ReaderError:
            raise
        except Exception as e:
            raise ReaderError(f"{p}: cannot read the bag's messages (corrupt or truncated?): "
                              f"{type(e).__name__}: {e}") from None

    return index, messages(), reader.close


# ---------------------------------------------------------------------- reading
def read_rosbag(path: str | Path, mapping: str | Path | ColumnMapping, *,
                interpolate_nan_s: float = 0.0) -> list[Recording]:
    """Read an MCAP file or a rosbag2 bag with a mapping (module docstring)."""
    p = Path(path)
    m = as_mapping(mapping)
    if m.kind != "ros":
        raise MappingError(f"{m.origin}: a ROS 2 bag needs channels that name a topic and a "
                           "field (topic = \"/imu/data\", field = \"linear_acceleration.y\")")
    if not p.exists():
        raise ReaderError(f"{p}: no such file or bag folder")
    specs = {ch: s.bus for ch, s in m.channels.items() if isinstance(s.bus, RosField)}
    topics = {f.topic for f in specs.values()}
    index, messages, close = (_mcap_messages(p, topics) if p.suffix.lower() == ".mcap"
                              else _rosbags_messages(p, topics))
    try:
        t_ns, vals, stamp_of = _collect(p, specs, index, messages)
    finally:
        close()
    notes = ["time stamps: " + "; ".join(f"{k}: {v}" for k, v in sorted(stamp_of.items()))]
    origin = min(min(ts) for ts in t_ns.values())
    streams = {}
    for ch in specs:
        t = (np.asarray(t_ns[ch], dtype=np.int64) - origin).astype(np.float64) * 1e-9
        v = np.asarray(vals[ch], dtype=np.float64)
        order = np.argsort(t, kind="stable")
        if np.any(order != np.arange(order.size)):
            notes.append(f"{ch}: messages of {specs[ch].topic} put in the order of their stamps")
            t, v = t[order], v[order]
        streams[ch] = (t, m.channels[ch].apply(v, ch, m.steering_ratio))
    recs = finish_streams(p, m, streams, notes, interpolate_nan_s, label="ROS 2", item="field")
    extra = ("time_origin_ns", str(origin))
    return [r.with_meta(extra=tuple(sorted({*r.meta.extra, extra}))) for r in recs]


def _collect(p: Path, specs: dict[str, RosField], index: dict[str, tuple[str, int | None]],
             messages: Iterator[Message]
             ) -> tuple[dict[str, list[int]], dict[str, list[float]], dict[str, str]]:
    """Per channel its stamps (ns) and values, and which stamps each topic got; raises for a
    topic or field the bag lacks, and for fewer messages than the bag's index counts."""
    for ch, f in specs.items():
        if f.topic not in index:
            close = _close(f.topic, index, n=3)
            raise ReaderError(f"{p}: no topic {f.topic} (for {ch})"
                              + (f"; close: {', '.join(close)}" if close else "")
                              + f". The bag has {len(index)} topics: "
                              + ", ".join(f"{t} ({ty})" for t, (ty, _) in sorted(index.items())))
    parts = {ch: f.parts() for ch, f in specs.items()}
    by_topic: dict[str, list[str]] = {}
    for ch, f in specs.items():
        by_topic.setdefault(f.topic, []).append(ch)
    t_ns: dict[str, list[int]] = {ch: [] for ch in specs}
    vals: dict[str, list[float]] = {ch: [] for ch in specs}
    seen: dict[str, int] = dict.fromkeys(by_topic, 0)
    stamp_of: dict[str, str] = {}
    for topic, msgtype, log_ns, msg in messages:
        seen[topic] += 1
        for ch in by_topic[topic]:
            if seen[topic] == 1:
                _check_field(p, ch, topic, msgtype, specs[ch], msg)
            header = _header_ns(msg) if specs[ch].stamp == "header" else None
            stamp_of.setdefault(topic if specs[ch].stamp == "header" else f"{topic} ({ch})",
                                "header stamps" if header is not None else "log (receive) times")
            t_ns[ch].append(log_ns if header is None else header)
            vals[ch].append(float(_field_value(msg, parts[ch])))
    for topic, n in seen.items():
        expected = index[topic][1]
        if expected is not None and n < expected:
            raise ReaderError(f"{p}: topic {topic}: {n} messages read, the bag's index says "
                              f"{expected}: the bag is truncated or corrupt")
    short = [ch for ch in specs if len(t_ns[ch]) < 2]
    if short:
        ch = short[0]
        raise ReaderError(f"{p}: topic {specs[ch].topic} holds {len(t_ns[ch])} message(s) (for "
                          f"{ch}); a channel needs at least 2")
    return t_ns, vals, stamp_of


__all__ = ["ROS_SUFFIXES", "fields_of", "is_rosbag2_dir", "read_rosbag"]
