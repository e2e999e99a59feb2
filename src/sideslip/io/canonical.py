"""The package's own format: one Parquet file per recording, schema and metadata inside.

Columns are ``t_s`` and the schema channels as float64; the file's key-value metadata holds
``sideslip.meta`` (the :class:`RecordingMeta` as JSON) and ``sideslip.format``. Reading what
was written gives back an identical recording (tested).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import ReaderError
from ..signals.recording import Recording, RecordingMeta
from ..signals.schema import CHANNELS

FORMAT_KEY = b"sideslip.format"
META_KEY = b"sideslip.meta"
FORMAT = b"sideslip-recording-1"


def write_canonical(rec: Recording, path: str | Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    cols = {"t_s": rec.t_s, **rec.channels}
    table = pa.table({k: pa.array(np.asarray(v), type=pa.float64()) for k, v in cols.items()})
    meta = rec.meta.to_dict()
    if np.isnan(meta["mu"]):
        meta["mu"] = None
    table = table.replace_schema_metadata({FORMAT_KEY: FORMAT, META_KEY: json.dumps(meta).encode()})
    pq.write_table(table, str(p), compression="zstd")
    return p


def is_canonical(path: Path) -> bool:
    if path.suffix.lower() != ".parquet" or not path.is_file():
        return False
    try:
        import pyarrow.parquet as pq

        md = pq.read_schema(str(path)).metadata or {}
    except Exception:
        return False
    return md.get(FORMAT_KEY) == FORMAT


def read_canonical(path: str | Path) -> Recording:
    import pyarrow.parquet as pq

    p = Path(path)
    try:
        table = pq.read_table(str(p))
    except Exception as e:
        raise ReaderError(f"{p}: cannot read as Parquet (empty or truncated?): {e}") from None
    md = table.schema.metadata or {}
    if md.get(FORMAT_KEY) != FORMAT:
        raise ReaderError(f"{p}: not a sideslip canonical recording (use a mapping file for "
                          "other Parquet files)")
    try:
        meta = RecordingMeta.from_dict(json.loads(md[META_KEY]))
    except (KeyError, json.JSONDecodeError, TypeError, AttributeError, ValueError) as e:
        raise ReaderError(f"{p}: recording metadata unreadable: {e}") from None
    try:
        names = table.column_names
    except UnicodeDecodeError as e:  # a corrupted column name in the file's schema
        raise ReaderError(f"{p}: column names unreadable (corrupt file?): {e}") from None
    if "t_s" not in names:
        raise ReaderError(f"{p}: no t_s column")
    unknown = [n for n in names if n not in CHANNELS]
    if unknown:
        raise ReaderError(f"{p}: unknown columns {unknown}")
    try:
        data = {n: np.asarray(table.column(n).to_numpy(), dtype=np.float64) for n in names}
    except (TypeError, ValueError) as e:
        raise ReaderError(f"{p}: a column is not float64 as the format requires: {e}") from None
    t = data.pop("t_s")
    return Recording(t, data, meta)
