"""
The MCAP scanner of the bag tools: a storage file read record by record.

:func:`scan_mcap` reads up to the last complete record (what a recorder or run killed with
SIGKILL leaves: no summary, no footer, which neither ``rosbags`` nor ``mcap`` open), checks
and decompresses the chunks and recovers the schemas, channels and messages.
"""

from binascii import crc32
import mmap
from pathlib import Path
import struct

from .bagio import BagError

MCAP_MAGIC = b'\x89MCAP0\r\n'
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
#: Message record fields before the data: channel id, sequence, log time, publish time.
_MSG = struct.Struct('<HIQQ')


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
    """
    What a record-by-record scan of an MCAP file found (tolerates a truncated tail).

    ``stop`` says where the scan ended: ``'footer'`` (a closed file), ``'eof'`` (the file ends
    before a footer or inside a record: a killed recorder, a truncated copy) or ``'corrupt'``
    (a record that cannot be what it claims: ``problem`` says which and where). Messages are
    counted up to the damage; a chunk whose outer record is intact but whose content is broken
    stops the count inside it, and the scan goes on with the next record.
    """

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
        self.stop = 'eof'
        self.problem = None      # first corruption found: text naming the offset
        self.closed_magic = False  # the file ends with the MCAP magic (it was closed)

    def _corrupt(self, text):
        if self.problem is None:
            self.problem = text
        self.stop = 'corrupt'

    def _message(self, body, keep):
        cid, _seq, log_time, _pub = _MSG.unpack_from(body, 0)
        if cid not in self.channels:
            raise ValueError(f'message on undefined channel {cid}')
        self.counts[cid] = self.counts.get(cid, 0) + 1
        if self.start is None or log_time < self.start:
            self.start = log_time
        if self.end is None or log_time > self.end:
            self.end = log_time
        if keep:
            self.messages.append((cid, log_time, bytes(body[_MSG.size:])))

    def _record(self, op, body, keep, offset):
        buf = _Buf(body)
        if op == 0x05:
            self._message(body, keep)
        elif op == 0x03:
            sid = buf.u16()
            self.schemas[sid] = (buf.string(), buf.string(), buf.raw(buf.u32()).decode('utf8'))
        elif op == 0x04:
            cid = buf.u16()
            sid = buf.u16()
            topic = buf.string()
            enc = buf.string()
            self.channels[cid] = (sid, topic, enc, buf.strmap())
            self.counts.setdefault(cid, 0)
        elif op == 0x06:
            buf.u64()
            buf.u64()
            size = buf.u64()
            crc = buf.u32()
            compression = buf.string()
            records = buf.raw(buf.u64())
            records = _decompress(records, compression, size)
            if len(records) != size:
                raise ValueError('chunk size mismatch')
            if crc and crc32(records) != crc:
                raise ValueError('chunk checksum mismatch')
            self._chunk(records, keep, offset)
        elif op == 0x02:
            self.complete = True
        elif op == 0x00 or 0x11 <= op < 0x80:
            raise ValueError(f'unknown record opcode 0x{op:02x}')

    def _chunk(self, data, keep, offset):
        """Read the records of one chunk (schemas, channels, messages) up to a broken one."""
        pos, n = 0, len(data)
        message = self._message
        while pos < n:
            if pos + 9 > n:
                raise ValueError('broken record inside the chunk')
            op = data[pos]
            length = _U64.unpack_from(data, pos + 1)[0]
            end = pos + 9 + length
            if end > n or op not in (0x03, 0x04, 0x05):
                raise ValueError('broken record inside the chunk')
            body = memoryview(data)[pos + 9:end]
            if op == 0x05:
                message(body, keep)
            else:
                self._record(op, body, keep, offset)
            pos = end

    def _records(self, data, pos, keep, top=False):
        n = len(data)
        while pos + 9 <= n:
            op = data[pos]
            length = _U64.unpack_from(data, pos + 1)[0]
            end = pos + 9 + length
            if end > n:
                if self.closed_magic:
                    self._corrupt(f'record at offset {pos} runs past the end of the file')
                return pos
            try:
                self._record(op, memoryview(data)[pos + 9:end], keep, pos)
            except BagError:
                raise
            except Exception as exc:  # a record that cannot be what its opcode says
                self._corrupt(f'{exc} at offset {pos}')
                if op != 0x06:  # the record stream itself is broken: nothing after it counts
                    return pos
            pos = end
            self.valid_bytes = pos
            if op == 0x02:
                self.stop = 'footer' if self.problem is None else 'corrupt'
                if n - pos != len(MCAP_MAGIC) or bytes(data[pos:]) != MCAP_MAGIC:
                    self._corrupt(f'bytes after the footer at offset {pos}')
                return pos
        if self.closed_magic and self.problem is None:
            self._corrupt('the file ends with the MCAP magic but holds no footer')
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
            scan.closed_magic = (scan.size >= 2 * len(MCAP_MAGIC) + 9
                                 and data[-len(MCAP_MAGIC):] == MCAP_MAGIC)
            scan.valid_bytes = len(MCAP_MAGIC)
            scan._records(data, len(MCAP_MAGIC), keep_messages, top=True)
    return scan
