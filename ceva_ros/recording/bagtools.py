"""
Bag tools: the ``ros2 bag info`` summary, repair of a bag left by a killed recorder, reading.

A recorder killed with SIGKILL leaves no ``metadata.yaml`` and, for MCAP, a file without its
summary and footer (which neither ``rosbags`` nor ``mcap`` open). ``repair_bag`` scans the
storage file record by record up to the last complete one, rewrites a complete MCAP file with
the recovered schemas, channels (offered QoS, type hash) and messages, and writes the missing
``metadata.yaml``. For sqlite3 the committed rows are counted and only the metadata is written.
"""

from binascii import crc32
import datetime
import mmap
import os
from pathlib import Path
import sqlite3
import struct

from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
import yaml

from .bagio import BagError, BagWriter, human_size, write_metadata

MCAP_MAGIC = b'\x89MCAP0\r\n'
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')


class _Buf:
    """Little-endian MCAP field reader over a bytes-like object."""

    def __init__(self, data, pos=0):
        self.data, self.pos = data, pos

    def u16(self):
        v = _U16.unpack_from(self.data, self.pos)[0]
        self.pos += 2
        return v

    def u32(self):
        v = _U32.unpack_from(self.data, self.pos)[0]
        self.pos += 4
        return v

    def u64(self):
        v = _U64.unpack_from(self.data, self.pos)[0]
        self.pos += 8
        return v

    def raw(self, n):
        if self.pos + n > len(self.data):
            raise ValueError('truncated field')
        v = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        return v

    def string(self):
        return self.raw(self.u32()).decode('utf8')

    def strmap(self):
        end = self.u32() + self.pos
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out


def _decompress(data, compression, size):
    if compression == '':
        return data
    if compression == 'zstd':
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    if compression == 'lz4':
        from lz4.frame import decompress
        return decompress(data)
    raise BagError(f'unsupported MCAP chunk compression {compression!r}')


class McapScan:
    """What a record-by-record scan of an MCAP file found (tolerates a truncated tail)."""

    def __init__(self):
        """Start empty."""
        self.schemas = {}        # id -> (name, encoding, data)
        self.channels = {}       # id -> (schema id, topic, encoding, metadata dict)
        self.counts = {}         # channel id -> messages
        self.messages = []       # (channel id, log time, data) when kept
        self.start = None
        self.end = None
        self.complete = False    # footer seen
        self.valid_bytes = 0     # file length up to the last complete record
        self.size = 0

    def _record(self, op, body, keep):
        buf = _Buf(body)
        if op == 0x03:
            sid = buf.u16()
            self.schemas[sid] = (buf.string(), buf.string(), buf.raw(buf.u32()).decode('utf8'))
        elif op == 0x04:
            cid = buf.u16()
            sid = buf.u16()
            topic = buf.string()
            enc = buf.string()
            self.channels[cid] = (sid, topic, enc, buf.strmap())
            self.counts.setdefault(cid, 0)
        elif op == 0x05:
            cid = buf.u16()
            buf.u32()
            log_time = buf.u64()
            buf.u64()
            self.counts[cid] = self.counts.get(cid, 0) + 1
            self.start = log_time if self.start is None else min(self.start, log_time)
            self.end = log_time if self.end is None else max(self.end, log_time)
            if keep:
                self.messages.append((cid, log_time, bytes(body[buf.pos:])))
        elif op == 0x06:
            buf.u64()
            buf.u64()
            size = buf.u64()
            crc = buf.u32()
            compression = buf.string()
            records = buf.raw(buf.u64())
            records = _decompress(records, compression, size)
            if crc and crc32(records) != crc:
                raise ValueError('chunk checksum mismatch')
            self._records(records, 0, keep)
        elif op == 0x02:
            self.complete = True

    def _records(self, data, pos, keep, top=False):
        n = len(data)
        while pos + 9 <= n:
            op = data[pos]
            length = _U64.unpack_from(data, pos + 1)[0]
            end = pos + 9 + length
            if end > n:
                break
            if op == 0x06 and top:
                # A chunk counts only when it is complete and decodes; keep state consistent.
                saved = (dict(self.counts), len(self.messages), self.start, self.end)
                try:
                    self._record(op, memoryview(data)[pos + 9:end], keep)
                except Exception:  # truncated or corrupt chunk: stop before it
                    self.counts, self.start, self.end = saved[0], saved[2], saved[3]
                    del self.messages[saved[1]:]
                    break
            else:
                try:
                    self._record(op, memoryview(data)[pos + 9:end], keep)
                except (ValueError, struct.error):
                    break
            pos = end
            if top:
                self.valid_bytes = pos
            if op == 0x02:
                break
        return pos


def scan_mcap(path, keep_messages=False):
    """Scan an MCAP file record by record; return an ``McapScan``."""
    scan = McapScan()
    path = Path(path)
    scan.size = path.stat().st_size
    with path.open('rb') as f:
        if scan.size < len(MCAP_MAGIC) or f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f'{path} is not an MCAP file (bad magic)')
        if scan.size == len(MCAP_MAGIC):
            return scan
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            scan.valid_bytes = len(MCAP_MAGIC)
            scan._records(data, len(MCAP_MAGIC), keep_messages, top=True)
    return scan


def _storage_file(bag_dir):
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob('*.mcap')) + sorted(bag_dir.glob('*.db3'))
    if not files:
        raise BagError(f'{bag_dir} holds no .mcap or .db3 storage file')
    if len(files) > 1:
        raise BagError(f'{bag_dir} holds several storage files: {[f.name for f in files]}')
    return files[0]


def repair_bag(bag_dir, force=False, keep_original=False):
    """
    Write the missing ``metadata.yaml`` of ``bag_dir`` from its storage file.

    MCAP: a file without summary (recorder killed) is rewritten complete from the scan; the
    original is kept as ``<file>.orig`` with ``keep_original``. Returns a dict with
    ``topics`` (name -> count), ``messages``, ``rewritten`` and ``storage``. With a metadata file
    present, nothing is done unless ``force``.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir} is not a directory')
    if (bag_dir / 'metadata.yaml').exists() and not force:
        raise BagError(f'{bag_dir}/metadata.yaml exists; nothing to repair (use --force)')
    storage = _storage_file(bag_dir)
    if storage.suffix == '.db3':
        return _repair_sqlite(bag_dir, storage)
    return _repair_mcap(bag_dir, storage, keep_original)


def _qos_list(text):
    return dump_qos_v9(parse_qos(text)) if text else []


def _repair_mcap(bag_dir, storage, keep_original):
    scan = scan_mcap(storage, keep_messages=True)
    rewritten = False
    if not scan.complete:
        tmp_dir = bag_dir / '.repair'
        if tmp_dir.exists():
            import shutil
            shutil.rmtree(tmp_dir)
        writer = BagWriter(tmp_dir, 'mcap')
        writer.open()
        conns = {}
        for cid in sorted(scan.channels):
            sid, topic, enc, meta = scan.channels[cid]
            name, _, msgdef = scan.schemas.get(sid, ('', '', ''))
            conns[cid] = writer.add_connection(
                topic, name, msgdef=msgdef, rihs01=meta.get('topic_type_hash') or 'RIHS01_',
                serialization_format=enc,
                offered_qos_profiles=parse_qos(meta.get('offered_qos_profiles', '')))
        for cid, stamp, data in sorted(scan.messages, key=lambda m: m[1]):
            if cid in conns:
                writer.write(conns[cid], stamp, data)
        writer.close()
        new_file = tmp_dir / f'{tmp_dir.name}.mcap'
        if keep_original:
            storage.rename(storage.with_name(storage.name + '.orig'))
        os.replace(new_file, storage)
        (tmp_dir / 'metadata.yaml').unlink()
        tmp_dir.rmdir()
        rewritten = True
    topics = []
    for cid in sorted(scan.channels):
        sid, topic, enc, meta = scan.channels[cid]
        name = scan.schemas.get(sid, ('',))[0]
        topics.append((topic, name, enc, _qos_list(meta.get('offered_qos_profiles', '')),
                       meta.get('topic_type_hash', ''), scan.counts.get(cid, 0)))
    start = scan.start or 0
    duration = (scan.end - scan.start) if scan.start is not None else 0
    write_metadata(bag_dir, 'mcap', storage.name, start, duration, topics)
    return {'storage': 'mcap', 'rewritten': rewritten,
            'topics': {t[0]: t[5] for t in topics}, 'messages': sum(t[5] for t in topics)}


def _repair_sqlite(bag_dir, storage):
    try:
        conn = sqlite3.connect(str(storage))
        rows = conn.execute(
            'SELECT id, name, type, serialization_format, offered_qos_profiles, '
            'type_description_hash FROM topics ORDER BY id').fetchall()
        counts = dict(conn.execute(
            'SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id').fetchall())
        start, end = conn.execute('SELECT MIN(timestamp), MAX(timestamp) FROM messages').fetchone()
        conn.close()
    except sqlite3.DatabaseError as exc:
        raise BagError(f'cannot read {storage}: {exc}') from exc
    topics = [(name, msgtype, fmt, _qos_list(qos), rihs01, counts.get(tid, 0))
              for tid, name, msgtype, fmt, qos, rihs01 in rows]
    write_metadata(bag_dir, 'sqlite3', storage.name, start or 0,
                   (end - start) if start is not None else 0, topics)
    return {'storage': 'sqlite3', 'rewritten': False,
            'topics': {t[0]: t[5] for t in topics}, 'messages': sum(t[5] for t in topics)}


def read_metadata(bag_dir):
    """Return the ``rosbag2_bagfile_information`` mapping of ``bag_dir/metadata.yaml``."""
    path = Path(bag_dir) / 'metadata.yaml'
    if not path.is_file():
        raise BagError(f'{path} is missing: the recorder did not close the bag; '
                       f'run `ceva-bench bag repair {bag_dir}`')
    try:
        return yaml.safe_load(path.read_text('utf8'))['rosbag2_bagfile_information']
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'{path} is not rosbag2 metadata: {exc}') from exc


def _stamp(ns):
    t = datetime.datetime.fromtimestamp(ns // 1_000_000_000)
    day = t.strftime('%b %e %Y %H:%M:%S')
    return f'{day}.{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})'


def bag_info_text(bag_dir):
    """Return the summary ``ros2 bag info DIR`` prints for a bag (Jazzy layout)."""
    meta = read_metadata(bag_dir)
    bag_dir = Path(bag_dir)
    size = sum(f.stat().st_size for f in bag_dir.iterdir() if f.is_file())
    start = meta['starting_time']['nanoseconds_since_epoch']
    duration = meta['duration']['nanoseconds']
    pad = ' ' * 19
    lines = []
    files = meta.get('relative_file_paths') or []
    lines.append(f'{"Files:":<19}' + ('\n' + pad).join(files))
    lines.append(f'{"Bag size:":<19}{human_size(size)}')
    lines.append(f'{"Storage id:":<19}{meta.get("storage_identifier", "")}')
    lines.append(f'{"ROS Distro:":<19}{meta.get("ros_distro", "")}')
    lines.append(f'{"Duration:":<19}{duration // 1_000_000_000}.{duration % 1_000_000_000:09d}s')
    lines.append(f'{"Start:":<19}{_stamp(start)}')
    lines.append(f'{"End:":<19}{_stamp(start + duration)}')
    lines.append(f'{"Messages:":<19}{meta.get("message_count", 0)}')
    topics = meta.get('topics_with_message_count') or []
    rows = [f'Topic: {t["topic_metadata"]["name"]} | Type: {t["topic_metadata"]["type"]} | '
            f'Count: {t["message_count"]} | '
            f'Serialization Format: {t["topic_metadata"]["serialization_format"]}'
            for t in topics]
    lines.append(f'{"Topic information:":<19}' + ('\n' + pad).join(rows))
    lines.append(f'{"Service:":<19}0')
    lines.append(f'{"Service information:":<19}')
    return '\n'.join(lines) + '\n'


def open_reader(bag_dir):
    """Open a bag with rosbags' reader, turning a missing metadata file into a clear error."""
    read_metadata(bag_dir)
    try:
        reader = Reader(Path(bag_dir))
        reader.open()
    except Exception as exc:
        raise BagError(f'cannot open bag {bag_dir}: {exc}') from exc
    return reader
