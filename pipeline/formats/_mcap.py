"""The one MCAP record walker of the trace and bag readers.

Records come in file order, on the ``mcap`` library's opcodes and record classes, every length
checked before anything is allocated: a record may not claim more than the bytes left in the
file nor more than twice ``max_inflate``; a chunk may not claim to inflate past ``max_inflate``,
and its fields must lie inside it. Message records (in chunks or not) are unpacked directly from
the bytes, as ``(channel id, log time, data)`` tuples: ingest reads them by the million.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Header, Metadata, Schema

# What one chunk may inflate to, unless the reader is told otherwise: 256 times the trace
# writer's chunks, far below what would hurt a machine running two readers.
MAX_INFLATE = 16 * 1024 * 1024
MAGIC = b"\x89MCAP0\r\n"
MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
_BLOCK = 1 << 20
_READERS: dict[int, Any] = {
    Opcode.HEADER: Header,
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
    Opcode.ATTACHMENT: Attachment,
}
_SUMMARY = (Opcode.SCHEMA, Opcode.CHANNEL)  # of the summary only these are read (again)
_SKIPPED = (Opcode.MESSAGE_INDEX, Opcode.DATA_END)  # bounded by the file alone
_OWN = (Opcode.CHUNK, Opcode.MESSAGE)  # unpacked here, not by the record classes


class RecordFault(Exception):
    """A fault of the file found by a reader, already phrased for a user."""


@dataclass
class Progress:
    """How far reading got: what a salvaged file lost is told from this."""

    data_end: bool = False  # the whole data section was read (damage only in the summary)
    offset: int = 0  # byte offset after the last whole record


def records(
    stream: IO[bytes],
    *,
    max_inflate: int = MAX_INFLATE,
    attachments: bool = False,
    data_crc: bool = False,
    progress: Progress | None = None,
) -> Iterator[object]:
    """The records of one MCAP file, in order: Header, Schema, Channel, Metadata, DataEnd (and
    Attachment records when ``attachments``), messages as (channel id, log time, data) tuples.

    Chunks are broken up (CRCs checked); indexes and statistics are skipped unread; of the
    summary only schemas and channels are read. ``data_crc``: the data section's CRC is checked
    at its end. Raises RecordFault (or the record classes' own errors) on a corrupt file.
    """
    prog = progress if progress is not None else Progress()
    size = os.fstat(stream.fileno()).st_size
    head = stream.read(8)
    if head != MAGIC:
        raise RecordFault("not an MCAP file (bad magic)")
    crc = zlib.crc32(head) if data_crc else 0
    summary = False
    pos = prog.offset = 8
    while True:
        head = stream.read(9)
        if len(head) < 9:
            raise RecordFault(
                "truncated: file ends before the data end record"
                if not head
                else "truncated: file ends inside a record"
            )
        op, length = _RECORD.unpack(head)
        at, pos = pos, pos + 9
        left = size - pos
        if length > left:
            raise RecordFault(
                f"truncated or corrupt MCAP: a record (op 0x{op:02x}) at byte {at} claims "
                f"{length} bytes, past the end of the file ({left} left)"
            )
        if length > 2 * max_inflate and op not in _SKIPPED:
            raise RecordFault(
                f"corrupt MCAP: a record (op 0x{op:02x}) at byte {at} claims {length} "
                f"bytes, over the limit of {2 * max_inflate} (twice max_inflate)"
            )
        pos += length
        if op == Opcode.FOOTER:
            stream.seek(length, 1)
            if stream.read(8) != MAGIC:
                raise RecordFault("corrupt MCAP: the file does not end with the MCAP magic")
            return
        hashed = data_crc and not summary
        if op == Opcode.DATA_END:
            body = stream.read(min(length, 4))
            if hashed:
                _check_data_crc(body, crc)
            stream.seek(length - len(body), 1)
            summary, prog.data_end, prog.offset = True, True, pos
            yield DataEnd(data_section_crc=0)
            continue
        if hashed:
            crc = zlib.crc32(head, crc)
        wanted = op in _SUMMARY if summary else op in _READERS or op in _OWN
        if not wanted or (op == Opcode.ATTACHMENT and not attachments):
            crc = _skip(stream, length, crc if hashed else None)
            continue
        body = stream.read(length)
        if len(body) < length:
            raise RecordFault("truncated: file ends inside a record")
        if hashed:
            crc = zlib.crc32(body, crc)
        if op == Opcode.CHUNK:
            yield from chunk_records(_chunk(body, at), max_inflate, pos)
        elif op == Opcode.MESSAGE:
            yield _message(body, 0, length, f"a message record at byte {at}")
        else:
            yield _READERS[op].read(ReadDataStream(io.BytesIO(body)))
        prog.offset = pos


def _skip(stream: IO[bytes], length: int, crc: int | None) -> int:
    """Pass over a record's body; hashed into the data section's CRC where one is kept."""
    if crc is None:
        stream.seek(length, 1)
        return 0
    while length > 0:
        block = stream.read(min(length, _BLOCK))
        if not block:
            raise RecordFault("truncated: file ends inside a record")
        crc = zlib.crc32(block, crc)
        length -= len(block)
    return crc


def _check_data_crc(body: bytes, crc: int) -> None:
    if len(body) >= 4:
        (want,) = struct.unpack_from("<I", body, 0)
        if want != 0 and want != crc:
            raise RecordFault(f"CRC mismatch (data section crc expected {want}, calculated {crc})")


def _message(data: bytes, start: int, end: int, where: str) -> tuple[int, int, bytes]:
    if end - start < MESSAGE_HEAD.size:
        raise RecordFault(
            f"corrupt MCAP: {where} is {end - start} bytes, shorter than its "
            f"{MESSAGE_HEAD.size}-byte head"
        )
    ch, _, log_time, _ = MESSAGE_HEAD.unpack_from(data, start)
    return ch, log_time, data[start + MESSAGE_HEAD.size : end]


def _chunk(body: bytes, at: int) -> Chunk:
    """A chunk record's fields, each length checked against the record's bytes."""

    def fault(what: str) -> RecordFault:
        return RecordFault(f"corrupt MCAP: the chunk at byte {at} {what}")

    if len(body) < 32:
        raise fault(f"is {len(body)} bytes, shorter than its fixed fields")
    start, end, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
    (n,) = struct.unpack_from("<I", body, 28)
    if 32 + n + 8 > len(body):
        raise fault(f"claims a compression name of {n} bytes, past its end")
    comp = body[32 : 32 + n].decode()
    (dlen,) = struct.unpack_from("<Q", body, 32 + n)
    if 40 + n + dlen > len(body):
        raise fault(f"claims {dlen} bytes of records, past its end ({len(body) - 40 - n} left)")
    return Chunk(
        compression=comp,
        data=body[40 + n : 40 + n + dlen],
        message_end_time=end,
        message_start_time=start,
        uncompressed_crc=crc,
        uncompressed_size=size,
    )


def chunk_records(
    chunk: Chunk, max_inflate: int = MAX_INFLATE, offset: int = -1
) -> Iterator[object]:
    """The records of one chunk: messages as (channel id, log time, data) tuples, schemas and
    channels as mcap records. A chunk that claims to inflate past ``max_inflate`` bytes is
    refused before decompressing. ``offset``: where the chunk ends, for messages."""
    where = f"the chunk ending at byte {offset}" if offset >= 0 else "a chunk"
    if chunk.uncompressed_size > max_inflate:
        raise RecordFault(
            f"decompression bomb: {where} claims "
            f"{chunk.uncompressed_size} bytes uncompressed, over the limit of {max_inflate} "
            "(max_inflate)"
        )
    data = _inflate(chunk, where)
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise RecordFault(
            f"CRC mismatch (chunk crc expected {chunk.uncompressed_crc}, "
            f"calculated {zlib.crc32(data)})"
        )
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            raise RecordFault(f"corrupt MCAP: {where} ends inside a record head")
        op, length = _RECORD.unpack_from(data, pos)
        body, end = pos + 9, pos + 9 + length
        if end > n:
            raise RecordFault(f"corrupt MCAP: a record runs past the end of {where}")
        if op == Opcode.MESSAGE:
            yield _message(data, body, end, f"a message record in {where}")
        elif op in _SUMMARY:
            yield _READERS[op].read(ReadDataStream(io.BytesIO(data[body:end])))
        pos = end


def _inflate(chunk: Chunk, where: str) -> bytes:
    try:
        if chunk.compression == "zstd":
            data: bytes = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        elif chunk.compression == "lz4":
            data = lz4.frame.LZ4FrameDecompressor().decompress(
                chunk.data, max_length=chunk.uncompressed_size
            )
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise RecordFault(f"unsupported chunk compression {chunk.compression!r}")
    except (zstandard.ZstdError, RuntimeError) as exc:
        raise RecordFault(
            f"corrupt MCAP: {where} does not decompress "
            f"({chunk.compression}: {' '.join(str(exc).split())})"
        ) from exc
    if len(data) != chunk.uncompressed_size:
        raise RecordFault(
            f"corrupt MCAP: {where} inflates to {len(data)} bytes, "
            f"not the {chunk.uncompressed_size} it claims"
        )
    return data


def describe_fault(exc: BaseException) -> str:
    """A reader failure as a user reads it: what is wrong with the file, on one line."""
    name = type(exc).__name__
    text = " ".join(str(exc).split()) or name
    if isinstance(exc, RecordFault):
        return text
    if isinstance(exc, MemoryError):
        return "corrupt MCAP: a record claims more memory than this machine has (MemoryError)"
    if isinstance(exc, OverflowError):
        return f"corrupt MCAP: a length or count in a record is out of range ({text})"
    if isinstance(exc, UnicodeDecodeError):
        return f"corrupt MCAP: a text field of a record is not UTF-8 ({exc.reason})"
    if "CRC" in name or "crc" in text.lower():
        return f"CRC mismatch ({text})"
    if isinstance(exc, EOFError | struct.error) or "EndOfFile" in name:
        return "truncated: file ends inside a record"
    return f"corrupt MCAP ({name}: {text[:200]})"
