"""rosbag2 bags written with ``rosbags``, made crash-safe; and their repair (reindex).

No rclpy import: this module only uses rosbags, so it can be tested and reused alone.

Crash safety
------------
rosbags' MCAP writer keeps the current chunk (up to 1 MiB) in memory and writes
the summary section and footer only in ``close()``: after a SIGKILL the file has
no footer and rosbags' reader refuses it; ``metadata.yaml`` does not exist yet.

:class:`CheckpointWriter` adds :meth:`CheckpointWriter.checkpoint`, called by the
recorder at least once per second. For MCAP it closes the pending chunk and
writes, **in one** ``pwrite``, that chunk + its message indexes + a complete
summary section + footer at the position where the previous summary started
(the summary of checkpoint *n* is overwritten by the chunk of checkpoint *n+1*).
So after every checkpoint the ``.mcap`` file is a complete, valid MCAP file, and
``metadata.yaml`` is rewritten next to it (atomically, by rename) with the
counts of what is in the file. A SIGKILL loses only the messages since the last
checkpoint. For sqlite3 a checkpoint is a ``COMMIT``.

If the process dies *during* the ``pwrite`` (a window of microseconds) the tail
can be torn; :func:`reindex` (``auv bag reindex DIR``) then scans the file,
keeps every complete chunk, rewrites the bag and regenerates ``metadata.yaml``.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import struct
from collections import defaultdict
from io import StringIO
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import McapWriter, decompress, get_qos
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class _TailFile:
    """File object for :class:`McapWriter`: writes are buffered and committed by ``pwrite``.

    ``base`` is the file offset of the first buffered byte. In checkpoint mode
    ``close()`` commits the buffer and keeps the file open, forgetting the bytes
    after ``keep`` (the summary), which the next commit overwrites.
    """

    def __init__(self, path: Path, base: int) -> None:
        self.fd = os.open(path, os.O_RDWR)
        self.base = base
        self.buf = bytearray()
        self.keep: int | None = None  # not None while a checkpoint is being written

    def write(self, data: bytes | bytearray | memoryview) -> int:
        self.buf += data
        return len(data)

    def tell(self) -> int:
        return self.base + len(self.buf)

    def flush(self) -> None:
        """Nothing: data reaches the file only in a commit (a complete MCAP each time)."""

    def _commit(self) -> None:
        view = memoryview(self.buf)
        offset = self.base
        while view:
            written = os.pwrite(self.fd, view, offset)
            view = view[written:]
            offset += written
        os.ftruncate(self.fd, self.base + len(self.buf))

    def close(self) -> None:
        self._commit()
        if self.keep is not None:
            del self.buf[: self.keep - self.base]
            self.buf.clear()  # the summary after ``keep`` is rewritten by the next commit
            self.base = self.keep
            self.keep = None
            return
        os.close(self.fd)
        self.fd = -1


class CheckpointMcapWriter(McapWriter):
    """rosbags' MCAP storage writer whose file is a complete MCAP after each checkpoint."""

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.bio.flush()
        header_end = self.bio.tell()
        self.bio.close()
        self.bio = _TailFile(self.path, header_end)  # type: ignore[assignment]

    def checkpoint(self, version: int, metadata: str) -> None:
        """Close the pending chunk and commit chunk + summary + footer; keep writing afterwards."""
        if self.chunk.bio.tell():
            self.close_chunk()
        self.bio.keep = self.bio.tell()  # type: ignore[attr-defined]
        McapWriter.close(self, version, metadata)  # writes the summary, "closes" = commits


class CheckpointSqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 storage writer that commits at every checkpoint."""

    def checkpoint(self, version: int, metadata: str) -> None:
        _ = version, metadata
        self.conn.commit()


class CheckpointWriter(Writer):
    """A rosbags ``Writer`` (rosbag2 v9 by default) with :meth:`checkpoint` for crash safety.

    Parameters
    ----------
    path : Path or str
        Bag directory to create (must not exist).
    storage : str
        ``"mcap"`` (default, like Jazzy) or ``"sqlite3"``.
    version : int
        rosbag2 metadata version, 9 (Jazzy) or 8.
    """

    STORAGE_PLUGINS = {
        StoragePlugin.SQLITE3: CheckpointSqlite3Writer,
        StoragePlugin.MCAP: CheckpointMcapWriter,
    }

    def __init__(self, path: Path | str, storage: str = "mcap", version: int = 9) -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {sorted(STORAGES)}, got {storage!r}")
        super().__init__(path, version=version, storage_plugin=STORAGES[storage])

    def metadata_dict(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` of what was written so far (as ``close()`` writes it)."""
        assert self.storage is not None
        dump_qos = dump_qos_v9 if self.version >= 9 else dump_qos_v8
        name = self.storage.path.name
        duration = max(0, self.max_timestamp - self.min_timestamp)
        start = self.min_timestamp if self.max_timestamp else 0
        count = sum(self.counts.values())
        return {
            "version": self.version,
            "storage_identifier": self.storage_plugin.name.lower(),
            "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": c.ext.serialization_format,
                        "offered_qos_profiles": dump_qos(c.ext.offered_qos_profiles),
                        "type_description_hash": c.digest,
                    },
                    "message_count": self.counts[c.id],
                }
                for c in self.connections
                if isinstance(c.ext, ConnectionExtRosbag2)
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": self.custom_data or None,
            "ros_distro": "rosbags",
        }

    def checkpoint(self) -> None:
        """Make everything written so far survive a SIGKILL: storage commit, then metadata.yaml."""
        if self.storage is None:
            return
        info = self.metadata_dict()
        # the YAML rosbags' Writer.close() writes (PyYAML would wrap and quote differently)
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        embedded, text = StringIO(), StringIO()
        yaml.dump(info, embedded)
        yaml.dump({"rosbag2_bagfile_information": info}, text)
        # everything slow (YAML dumps, the file write) before the storage commit: between the
        # commit and the rename, the only window in which a SIGKILL leaves metadata.yaml one
        # checkpoint behind the file, there is nothing but the rename
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(text.getvalue(), "utf8")
        self.storage.checkpoint(self.version, embedded.getvalue().strip())  # type: ignore[attr-defined]
        tmp.replace(self.metapath)


# ------------------------------------------------------------------ repair --
_MAGIC = b"\x89MCAP0\r\n"


def _records(data: bytes | memoryview, start: int, end: int):
    """Yield (opcode, body, offset) of the complete MCAP records in data[start:end]."""
    pos = start
    while pos + 9 <= end:
        op = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + size > end:
            return
        yield op, bytes(data[pos + 9 : pos + 9 + size]), pos
        pos += 9 + size


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    return body[pos + 4 : pos + 4 + n].decode(), pos + 4 + n


def scan_mcap(
    path: Path,
) -> tuple[
    dict[int, tuple[str, str, str]],
    dict[int, tuple[str, int, str, bytes]],
    list[tuple[int, int, bytes]],
]:
    """Everything recoverable from a (possibly truncated) rosbags-written MCAP file.

    Returns (schemas {id: (name, encoding, text)}, channels {id: (topic, schema id,
    encoding, metadata bytes)}, messages [(channel id, log time ns, data)]). A
    chunk that is cut off or whose CRC is wrong ends the scan.
    """
    data = path.read_bytes()
    if not data.startswith(_MAGIC):
        raise ValueError(f"{path} is not an MCAP file")
    schemas: dict[int, tuple[str, str, str]] = {}
    channels: dict[int, tuple[str, int, str, bytes]] = {}
    messages: list[tuple[int, int, bytes]] = []

    def inner(op: int, body: bytes) -> None:
        if op == 0x03:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, p = _string(body, 2)
            enc, p = _string(body, p)
            text, _ = _string(body, p)
            schemas[sid] = (name, enc, text)
        elif op == 0x04:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, p = _string(body, 4)
            enc, p = _string(body, p)
            (n,) = struct.unpack_from("<I", body, p)
            channels[cid] = (topic, sid, enc, body[p + 4 : p + 4 + n])
        elif op == 0x05:
            cid, _, log_time, _ = struct.unpack_from("<HIQQ", body, 0)
            messages.append((cid, log_time, body[22:]))

    for op, body, _ in _records(data, len(_MAGIC), len(data)):
        if op in (0x02, 0x0F):  # footer / data end: the rest is the summary
            break
        if op == 0x06:
            _, _, size, crc = struct.unpack_from("<QQQI", body, 0)
            compression, p = _string(body, 28)
            (csize,) = struct.unpack_from("<Q", body, p)
            if p + 8 + csize > len(body):
                break
            try:
                raw = decompress(body[p + 8 : p + 8 + csize], compression, size, crc)
            except Exception:  # noqa: BLE001 - a torn chunk ends what is recoverable
                break
            for iop, ibody, _ in _records(raw, 0, len(raw)):
                inner(iop, ibody)
        else:
            inner(op, body)
    return schemas, channels, messages


def reindex(bag: Path | str) -> dict[str, int]:
    """Repair a bag whose recorder was killed: rewrite the storage file and ``metadata.yaml``.

    Like ``ros2 bag reindex``: works when ``metadata.yaml`` is missing or stale and,
    for MCAP, when the file's end is torn. Returns {topic: message count} of the
    repaired bag. The original storage file is kept as ``<name>.orig``.
    """
    bag = Path(bag)
    mcaps = sorted(bag.glob("*.mcap"))
    dbs = sorted(bag.glob("*.db3"))
    if not mcaps and not dbs:
        raise ValueError(f"{bag}: no .mcap or .db3 file to reindex")
    old_hashes: dict[tuple[str, str], str] = {}
    meta = bag / "metadata.yaml"
    if meta.exists():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            for t in info.get("topics_with_message_count", []):
                md = t["topic_metadata"]
                old_hashes[(md["name"], md["type"])] = md.get("type_description_hash", "")
        except Exception:  # noqa: BLE001 - a broken metadata.yaml is what we repair
            pass
    typestore = get_typestore(Stores.ROS2_JAZZY)
    tmp = bag.with_name(bag.name + ".reindex")
    if tmp.exists():
        shutil.rmtree(tmp)
    counts: dict[str, int] = defaultdict(int)
    if mcaps:
        schemas, channels, messages = scan_mcap(mcaps[0])
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = {}
        for cid, (topic, sid, enc, md) in sorted(channels.items()):
            name, _, text = schemas[sid]
            digest = old_hashes.get((topic, name))
            if not digest:
                try:
                    digest = typestore.hash_rihs01(name)
                except Exception:  # noqa: BLE001 - a type not in the Jazzy store
                    digest = ""
            conns[cid] = writer.add_connection(
                topic,
                name,
                msgdef=text,
                rihs01=digest or "RIHS01_",
                serialization_format=enc,
                offered_qos_profiles=get_qos(md),
            )
        for cid, stamp, payload in sorted(messages, key=lambda m: m[1]):
            if cid in conns:
                writer.write(conns[cid], stamp, payload)
                counts[channels[cid][0]] += 1
        writer.close()
        src_file = mcaps[0]
        new_file = tmp / f"{tmp.name}.mcap"
    else:
        src_file = dbs[0]
        # opening read-write rolls back a hot journal left by a killed writer
        conn = sqlite3.connect(src_file)
        conn.execute("PRAGMA integrity_check")
        topics = conn.execute(
            "SELECT id, name, type, serialization_format, offered_qos_profiles, "
            "type_description_hash FROM topics"
        ).fetchall()
        defs = {
            r[0]: r[1]
            for r in conn.execute(
                "SELECT topic_type, encoded_message_definition FROM message_definitions"
            )
        }
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.SQLITE3)
        writer.open()
        conns = {}
        for tid, name, typ, fmt, qos, digest in topics:
            conns[tid] = (
                name,
                writer.add_connection(
                    name,
                    typ,
                    msgdef=defs.get(typ, ""),
                    rihs01=digest or "RIHS01_",
                    serialization_format=fmt,
                    offered_qos_profiles=parse_qos(qos),
                ),
            )
        for tid, stamp, payload in conn.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp"
        ):
            name, c = conns[tid]
            writer.write(c, stamp, payload)
            counts[name] += 1
        conn.close()
        writer.close()
        new_file = tmp / f"{tmp.name}.db3"
    # move the repaired file in under the original name, keep the original
    backup = src_file.with_name(src_file.name + ".orig")
    src_file.replace(backup)
    new_file.replace(src_file)
    info = yaml.safe_load((tmp / "metadata.yaml").read_text())
    bi = info["rosbag2_bagfile_information"]
    bi["relative_file_paths"] = [src_file.name]
    for f in bi.get("files", []):
        f["path"] = src_file.name
    meta_tmp = bag / "metadata.yaml.tmp"
    meta_tmp.write_text(yaml.safe_dump(info, sort_keys=False))
    meta_tmp.replace(meta)
    shutil.rmtree(tmp)
    return dict(counts)
